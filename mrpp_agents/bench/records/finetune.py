"""Fine-tuning cells (presets with a ``finetune`` experiment, :class:`~mrpp_agents.bench.
experiments.FinetuneGain`): PPO fine-tuning (:func:`mrpp_agents.rl.finetune`) of the
experiment's init for one training seed.

Its closed-loop test cells are :class:`~mrpp_agents.bench.records.rollout.RolloutRecord`
s of the ``finetune`` table (the init, ``bc``, and each run's ``best.pt``, ``finetuned``
with its seed, on the same test worlds), compared by :class:`~mrpp_agents.bench.records.
compare.CompareRecord` s (each run − ``bc``, and the mean over the runs − ``bc``).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from mrpp_agents.bench.records import checks, keys
from mrpp_agents.bench.records.base import CellRecord, RunContext

if TYPE_CHECKING:
    from mrpp_agents.bench.presets import Preset

PROGRESS = "progress.json"
"""The run's progress file (``mrpp_agents.rl.config.PROGRESS_FILE``, spelled here so the
records import without torch; a test checks they agree)."""


def _canonical(value: Any) -> str:
    """JSON text of ``value`` (an object from a record file, or JSON text), keys sorted."""
    return json.dumps(json.loads(value) if isinstance(value, str) else value, sort_keys=True)


@dataclass(frozen=True, kw_only=True)
class FinetuneRecord(CellRecord):
    """Fine-tune the preset's ``finetune.init`` with ``finetune.config`` (its ``seed``
    replaced by ``seed``) into ``runs/<key>``; a run directory that holds an unfinished
    run resumes (a changed setting that a resume cannot take fails the cell, naming it).

    Key: ``finetune/s{seed}``. Results: ``run_dir`` (relative to the bench folder),
    ``timesteps`` (team steps done), ``best_timesteps`` (the step ``best.pt`` holds: 0 is
    BC, so such a run deploys BC), ``best_val_success_rate`` and ``best`` (the whole best
    validation row of ``progress.json``, as JSON text; an object in the record file).
    Bound to (:mod:`.checks`): the run's ``progress.json`` (those four) and ``best.pt``.
    """

    kind: ClassVar[str] = "finetune"
    stage: ClassVar[int] = 3
    report_as: ClassVar[str] = "data"
    _decoders: ClassVar[dict] = {"best": _canonical}
    results: ClassVar[dict] = {
        "run_dir": checks.text(),
        "timesteps": checks.count(),
        "best_timesteps": checks.count(),
        "best_val_success_rate": checks.unit(),
        "best": checks.json_text(),
    }

    table: str = "finetune"
    seed: int
    run_dir: str | None = None
    timesteps: int | None = None
    best_timesteps: int | None = None
    best_val_success_rate: float | None = None
    best: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if isinstance(self.best, str) and checks.json_text().check(self.best) is None:
            object.__setattr__(self, "best", _canonical(self.best))

    @property
    def key(self) -> str:
        return keys.finetune(self.seed)

    @property
    def best_row(self) -> dict[str, Any] | None:
        """The best validation row (``progress.json``'s ``best``)."""
        return None if self.best is None else json.loads(self.best)

    def to_json(self) -> dict[str, Any]:
        out = super().to_json()
        out["best"] = self.best_row
        return out

    @classmethod
    def plan(cls, preset: Preset, only: frozenset[str]) -> list[FinetuneRecord]:
        if "finetune" not in only or preset.finetune is None:
            return []
        return [cls(seed=s) for s in preset.finetune.seeds]

    def _progress(self) -> str | None:
        return None if self.run_dir is None else f"{self.run_dir}/{PROGRESS}"

    def source_files(self, ctx: RunContext) -> list[Path]:
        if self.run_dir is None:
            return []
        return [ctx.root / self.run_dir / PROGRESS, ctx.root / self.run_dir / "best.pt"]

    def from_sources(self, root: Path) -> dict[str, tuple[Any, str]]:
        files = [] if self._progress() is None else [(self._progress(), _progress_values)]
        return checks.read_sources(root, files)

    def run(self, ctx: RunContext) -> FinetuneRecord:
        from mrpp_agents.rl.finetune import finetune  # lazy: torch and stable-baselines3
        from mrpp_agents.runs.checkpoint import LAST_FILE

        experiment = ctx.preset.finetune
        assert experiment is not None
        run_dir = ctx.root / "runs" / self.key
        config = dataclasses.replace(experiment.config, seed=self.seed)
        resume = (run_dir / PROGRESS).is_file() and (run_dir / LAST_FILE).is_file()
        finetune(experiment.init, run_dir, config, resume=resume, progress=False)
        values = _progress_values(run_dir / PROGRESS)
        return self.finished(run_dir=str(run_dir.relative_to(ctx.root)), **values)


def _progress_values(path: Path) -> dict[str, Any]:
    """The result fields a run's ``progress.json`` gives."""
    progress = checks.json_file(path)
    best = progress["best"]
    return {
        "timesteps": int(progress["timesteps"]),
        "best_timesteps": int(best["timesteps"]),
        "best_val_success_rate": float(best["success_rate"]),
        "best": _canonical(best),
    }
