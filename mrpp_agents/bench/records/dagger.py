"""DAgger cells (presets with a ``dagger`` config): closed-loop imitation with the online
expert (:func:`mrpp_agents.dagger.dagger`) from the best seed of each Table II model.

One cell per evaluation column × closed-loop model: the init is the run that the
column's Table II cell evaluates (best seed by validation accuracy among the training
cells it declares as inputs, trained on the column's
:data:`~mrpp_agents.bench.protocol.EVAL_WORLDS` data set), DAgger runs on that data set
into ``runs/<key>``, and a :class:`~mrpp_agents.bench.records.rollout.RolloutRecord`
with ``dagger=True`` (declaring this cell's key as its input) evaluates it beside its BC
init (Table II row ``<model> (dagger)``), with the paired closed-loop difference
DAgger − BC.

A DAgger run keeps the round with the best closed-loop validation SR, round 0 (the BC
init) included; the record names that round (``best_round``), so a row equal to BC says so.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from mrpp_agents.bench.protocol import EVAL_WORLDS
from mrpp_agents.bench.records import checks, keys
from mrpp_agents.bench.records.base import CellRecord, RunContext, best_by_validation

if TYPE_CHECKING:
    from mrpp_agents.bench.presets import Preset


@dataclass(frozen=True, kw_only=True)
class DaggerRecord(CellRecord):
    """DAgger from the best ``(dataset, model, hops)`` run with the preset's
    ``DaggerConfig``.

    Key: ``dagger/{map_type}/{model}/h{hops}``. Results: ``run_dir`` (relative to the
    bench folder), ``init_run``, ``best_round``, ``init_val_success_rate`` and
    ``best_val_success_rate`` (closed-loop validation, the rounds' own worlds). Bound to
    (:mod:`.checks`): the run's ``progress.json`` (those three numbers) and ``best.pt``.
    """

    kind: ClassVar[str] = "dagger"
    stage: ClassVar[int] = 3
    report_as: ClassVar[str] = "data"
    results: ClassVar[dict] = {
        "run_dir": checks.text(),
        "init_run": checks.text(),
        "best_round": checks.count(),
        "init_val_success_rate": checks.unit(),
        "best_val_success_rate": checks.unit(),
    }

    table: str = "table2"
    map_type: str
    model: str
    hops: int
    dataset: str
    run_dir: str | None = None
    init_run: str | None = None
    best_round: int | None = None
    init_val_success_rate: float | None = None
    best_val_success_rate: float | None = None

    @property
    def key(self) -> str:
        return keys.dagger(self.map_type, self.model, self.hops)

    @classmethod
    def plan(cls, preset: Preset, only: frozenset[str]) -> list[DaggerRecord]:
        if preset.dagger is None or "table2" not in only:
            return []
        return [
            cls(
                map_type=m,
                model=model,
                dataset=EVAL_WORLDS[m],
                hops=preset.table2_hops if model != "cnn" else preset.hops[0],
            )  # fmt: skip
            for m in preset.eval_map_types
            for model in preset.closed_loop_models
        ]

    def inputs(self, preset: Preset) -> tuple[str, ...]:
        """The training cells (one per seed) of the BC init: the run of the Table II
        cell of this column and model."""
        return tuple(
            keys.train("table1", self.dataset, self.model, self.hops, s) for s in preset.seeds
        )

    def init_dir(self, ctx: RunContext) -> Path:
        """The run directory of the best finished training cell by validation accuracy
        (``RuntimeError`` if none finished)."""
        best = best_by_validation(ctx.input(k) for k in self.inputs(ctx.preset))
        if best is None:
            raise RuntimeError(
                f"no finished training run for {self.dataset}/{self.model}/h{self.hops}"
            )
        return ctx.root / best.run_dir

    def source_files(self, ctx: RunContext) -> list[Path]:
        # lazy: torch (the records import without it)
        from mrpp_agents.dagger import PROGRESS_FILE
        from mrpp_agents.runs.checkpoint import BEST_FILE

        if self.run_dir is None:
            return []
        return [ctx.root / self.run_dir / PROGRESS_FILE, ctx.root / self.run_dir / BEST_FILE]

    def from_sources(self, root: Path) -> dict[str, tuple[Any, str]]:
        from mrpp_agents.dagger import PROGRESS_FILE  # lazy: torch

        def progress(path: Path) -> dict[str, Any]:
            data = checks.json_file(path)
            return {
                "best_round": data["best"]["round"],
                "init_val_success_rate": data["rows"][0]["val_success_rate"],
                "best_val_success_rate": data["best"]["val_success_rate"],
            }

        files = [] if self.run_dir is None else [(f"{self.run_dir}/{PROGRESS_FILE}", progress)]
        return checks.read_sources(root, files)

    def run(self, ctx: RunContext) -> DaggerRecord:
        from mrpp_agents.dagger import dagger  # lazy: torch

        assert ctx.preset.dagger is not None
        init = self.init_dir(ctx)
        out = ctx.root / "runs" / self.key
        config = dataclasses.replace(ctx.preset.dagger, workers=1)
        result = dagger(init, ctx.root / "data" / self.dataset, out, config,
                        resume=(out / "last.pt").exists(), progress=False)  # fmt: skip
        return self.finished(
            run_dir=str(out.relative_to(ctx.root)),
            init_run=str(init.relative_to(ctx.root)),
            best_round=int(result["best"]["round"]),
            init_val_success_rate=float(result["init"]["val_success_rate"]),
            best_val_success_rate=float(result["best"]["val_success_rate"]),
        )
