"""Closed-loop cells: a policy (the expert, or the best seed of a training cell) inside
the paper's safe sequential execution on ``eval_maps`` evaluation maps of one map type
(Table II, and Table III's FT/SR columns)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from mrpp_agents.bench.records.base import CellRecord, RecordError, RunContext
from mrpp_agents.bench.records.train import TrainRecord
from mrpp_env.validation import check_choice

if TYPE_CHECKING:
    from mrpp_agents.bench.presets import Preset

EXPERT = "expert"
ROLLOUT_TABLES: tuple[str, ...] = ("table2", "table3")


def _opt_float(x: Any) -> float | None:
    return None if x is None else float(x)


@dataclass(frozen=True)
class Estimate:
    """A metric's value and its 95 % bootstrap interval over maps (``None``: no interval).
    ``value`` may be ``nan`` (e.g. flowtime increase when no robot reached its goal)."""

    value: float
    ci_low: float | None = None
    ci_high: float | None = None

    @property
    def has_ci(self) -> bool:
        return (
            self.ci_low is not None
            and self.ci_high is not None
            and math.isfinite(self.ci_low)
            and math.isfinite(self.ci_high)
        )


@dataclass(frozen=True)
class Summary:
    """The pooled metrics of a closed-loop evaluation (``mrpp_agents.evaluate``'s
    ``summary``), as ``(name, Estimate)`` pairs in their original order."""

    metrics: tuple[tuple[str, Estimate], ...]

    def get(self, name: str) -> Estimate | None:
        return next((e for n, e in self.metrics if n == name), None)

    def to_json(self) -> dict[str, dict[str, float | None]]:
        return {
            n: {"value": e.value, "ci_low": e.ci_low, "ci_high": e.ci_high} for n, e in self.metrics
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Summary:
        """From ``{name: {"value", "ci_low", "ci_high"}}`` (a bare number: no interval)."""
        if not isinstance(data, dict):
            raise RecordError(f"summary must be an object of metrics, got {data!r}")
        metrics = []
        for name, m in data.items():
            if isinstance(m, dict):
                e = Estimate(
                    float(m["value"]), _opt_float(m.get("ci_low")), _opt_float(m.get("ci_high"))
                )
            else:
                e = Estimate(float(m))
            metrics.append((str(name), e))
        return cls(tuple(metrics))


@dataclass(frozen=True, kw_only=True)
class RolloutRecord(CellRecord):
    """Evaluate ``model`` (``"expert"``, or the best seed by validation accuracy of the
    training cells of (``dataset``, ``model``, ``hops``, ``variant``)) on ``eval_maps``
    maps of ``map_type``, seed 0, safe sequential execution, with the preset's
    ``EnvConfig``.

    Key: ``{table}/{map_type}/expert`` or ``{table}/{map_type}/{model}[-{variant}]/h{hops}``.
    Results: ``summary``, ``maps`` and the evaluated ``run_dir`` (``"expert"`` or
    relative to the bench folder).

    In the report: the ``rollout`` sections, row :attr:`row`, hops column :attr:`column`.
    """

    kind: ClassVar[str] = "rollout"
    stage: ClassVar[int] = 2
    report_as: ClassVar[str] = "rollout"
    _decoders: ClassVar[dict] = {"summary": Summary.from_json}

    map_type: str
    model: str
    hops: int | None = None
    dataset: str | None = None
    variant: str | None = None
    summary: Summary | None = None
    maps: int | None = None
    run_dir: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        check_choice("RolloutRecord", "table", self.table, ROLLOUT_TABLES)
        if self.model != EXPERT and (self.hops is None or self.dataset is None):
            raise RecordError(f"RolloutRecord of {self.model!r} needs hops and dataset")

    @property
    def name(self) -> str:
        return self.model if self.variant is None else f"{self.model}-{self.variant}"

    @property
    def key(self) -> str:
        if self.model == EXPERT:
            return f"{self.table}/{self.map_type}/{EXPERT}"
        return f"{self.table}/{self.map_type}/{self.name}/h{self.hops}"

    @property
    def row(self) -> str:
        """The report row: the model (Table II) or the variant (Table III)."""
        return self.model if self.table == "table2" else (self.variant or "bbf-sbf")

    @property
    def column(self) -> int | None:
        """The report's hops column (``None`` for the hop-independent expert; CNN in 1)."""
        if self.model == EXPERT:
            return None
        return 1 if self.model == "cnn" else self.hops

    def metric(self, name: str) -> Estimate | None:
        return None if self.summary is None else self.summary.get(name)

    @classmethod
    def plan(cls, preset: Preset, only: frozenset[str]) -> list[RolloutRecord]:
        """Table II: the expert and every model (from ``{map_type}-random``, at
        ``table2_hops``; CNN at the first hops) per evaluation map type. Table III: each
        variant on the map type of ``ablation_dataset``."""
        cells = []
        if "table2" in only:
            cells += [cls(table="table2", map_type=m, model=EXPERT) for m in preset.eval_map_types]
            for m in preset.eval_map_types:
                for model in preset.models:
                    hops = preset.table2_hops if model != "cnn" else preset.hops[0]
                    cells.append(
                        cls(
                            table="table2",
                            map_type=m,
                            model=model,
                            hops=hops,
                            dataset=f"{m}-random",
                        )
                    )
        if "table3" in only:
            map_type = preset.ablation_dataset.split("-", 1)[0]
            cells += [
                cls(
                    table="table3",
                    map_type=map_type,
                    model="geognn",
                    hops=preset.ablation_hops,
                    dataset=preset.ablation_dataset,
                    variant=v,
                )
                for v in preset.ablation_variants
            ]
        return cells

    def training_cells(self, preset: Preset) -> list[TrainRecord]:
        """The training cells (one per seed) whose best run this cell evaluates."""
        if self.model == EXPERT:
            return []
        table = "table1" if self.variant is None else "table3"
        return [
            TrainRecord(
                table=table,
                dataset=self.dataset,
                model=self.model,
                hops=self.hops,
                seed=s,
                variant=self.variant,
            )
            for s in preset.seeds
        ]

    def best_run(self, ctx: RunContext) -> Path:
        """The run directory of the finished training cell with the best validation
        accuracy (``RuntimeError`` if none finished)."""
        best, best_acc = None, -math.inf
        for cell in self.training_cells(ctx.preset):
            rec = ctx.load(cell.key)
            if isinstance(rec, TrainRecord) and rec.ok and rec.val_accuracy > best_acc:
                best, best_acc = ctx.root / rec.run_dir, rec.val_accuracy
        if best is None:
            raise RuntimeError(
                f"no finished training run for {self.dataset}/{self.name}/h{self.hops}"
            )
        return best

    def run(self, ctx: RunContext) -> RolloutRecord:
        from mrpp_agents.evaluate import evaluate

        policy = EXPERT if self.model == EXPERT else str(self.best_run(ctx))
        result = evaluate(
            policy,
            map_type=self.map_type,
            maps=ctx.preset.eval_maps,
            seed=0,
            safety=True,
            base_config=ctx.preset.env,
            progress=False,
        )
        run_dir = policy if policy == EXPERT else str(Path(policy).relative_to(ctx.root))
        return self.finished(
            summary=Summary.from_json(result.summary), maps=ctx.preset.eval_maps, run_dir=run_dir
        )
