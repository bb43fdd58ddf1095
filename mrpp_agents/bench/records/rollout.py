"""Closed-loop cells: a policy (the expert, a rule baseline, or the best seed of a training
cell, optionally with its edges dropped) inside the paper's safe sequential execution on
``eval_maps`` evaluation maps of one kind (Table II, and Table III's FT/SR columns)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from mrpp_agents.bench.records import checks
from mrpp_agents.bench.records.base import CellRecord, RecordError, RunContext
from mrpp_agents.bench.records.summary import Estimate, Summary
from mrpp_agents.bench.records.train import TrainRecord
from mrpp_env._util.validation import check_choice

if TYPE_CHECKING:
    from mrpp_agents.bench.presets import Preset

EXPERT = "expert"
FIXED_POLICIES: tuple[str, ...] = (EXPERT, "greedy", "greedy-safe")
"""Policies evaluated without a training cell (the expert and the rule baselines)."""
ROLLOUT_TABLES: tuple[str, ...] = ("table2", "table3")
NO_EDGES = "no-edges"
DAGGER = "dagger"


@dataclass(frozen=True, kw_only=True)
class RolloutRecord(CellRecord):
    """Evaluate ``model`` (a fixed policy of :data:`FIXED_POLICIES`, or the best seed by
    validation accuracy of the training cells of (``dataset``, ``model``, ``hops``,
    ``variant``)) on ``eval_maps`` maps of column ``map_type``, seed 0, safe sequential
    execution. The worlds are drawn, on the evaluation stream, from the config of the
    data set :data:`~mrpp_agents.bench.presets.EVAL_WORLDS` names for the column (the
    preset's ``EnvConfig`` with that data set's parameters). ``drop_edges`` runs the
    network with every communication link removed (:class:`~mrpp_agents.policies.protocol.
    NoCommunication`; the safety layer still sees its teammates): the closed-loop
    edge-drop ablation.

    Key: ``{table}/{map_type}/{fixed policy}`` or
    ``{table}/{map_type}/{model}[-{variant}]/h{hops}[/no-edges]``. Results: ``summary``,
    ``maps`` and the evaluated ``run_dir`` (the policy's name or relative to the bench
    folder); the per-map records go to ``runs/<key>/episodes.npz`` for comparison cells.

    In the report: the ``rollout`` sections, row :attr:`row`, hops column :attr:`column`.
    Bound to (:mod:`.checks`): ``runs/<key>/episodes.npz`` (``summary`` values and
    ``maps``, recomputed from the per-map records).
    """

    kind: ClassVar[str] = "rollout"
    stage: ClassVar[int] = 4
    report_as: ClassVar[str] = "rollout"
    _decoders: ClassVar[dict] = {"summary": Summary.from_json}
    results: ClassVar[dict] = {
        "summary": checks.summary(),
        "maps": checks.count(),
        "run_dir": checks.text(required=False),
    }

    map_type: str
    model: str
    hops: int | None = None
    dataset: str | None = None
    variant: str | None = None
    drop_edges: bool = False
    dagger: bool = False
    summary: Summary | None = None
    maps: int | None = None
    run_dir: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        check_choice("RolloutRecord", "table", self.table, ROLLOUT_TABLES)
        if self.fixed and self.drop_edges:
            raise RecordError(f"RolloutRecord of {self.model!r} has no edges to drop")
        if self.drop_edges and self.dagger:
            raise RecordError("RolloutRecord: drop_edges and dagger are separate cells")
        if self.fixed and self.dagger:
            raise RecordError(f"RolloutRecord of {self.model!r} has no DAgger run")
        if not self.fixed and (self.hops is None or self.dataset is None):
            raise RecordError(f"RolloutRecord of {self.model!r} needs hops and dataset")

    @property
    def fixed(self) -> bool:
        """A policy without a training cell (the expert or a rule)."""
        return self.model in FIXED_POLICIES

    @property
    def name(self) -> str:
        return self.model if self.variant is None else f"{self.model}-{self.variant}"

    @property
    def key(self) -> str:
        if self.fixed:
            return f"{self.table}/{self.map_type}/{self.model}"
        key = f"{self.table}/{self.map_type}/{self.name}/h{self.hops}"
        if self.dagger:
            return f"{key}/{DAGGER}"
        return f"{key}/{NO_EDGES}" if self.drop_edges else key

    @property
    def row(self) -> str:
        """The report row: the model (Table II) or the variant (Table III), with
        `` (no edges)`` for an edge-drop cell."""
        row = self.model if self.table == "table2" else (self.variant or "bbf-sbf")
        if self.dagger:
            return f"{row} ({DAGGER})"
        return f"{row} ({NO_EDGES})" if self.drop_edges else row

    @property
    def column(self) -> int | None:
        """The report's hops column (``None`` for the hop-independent expert; CNN and
        the rules in 1)."""
        if self.model == EXPERT:
            return None
        return 1 if self.model == "cnn" or self.fixed else self.hops

    def metric(self, name: str) -> Estimate | None:
        return None if self.summary is None else self.summary.get(name)

    @classmethod
    def plan(cls, preset: Preset, only: frozenset[str]) -> list[RolloutRecord]:
        """Table II: the expert, the rules and every closed-loop model (trained on the
        column's :data:`~mrpp_agents.bench.presets.EVAL_WORLDS` data set, at
        ``table2_hops``; CNN at the first hops; with ``edge_drop`` each GNN also without
        its edges) per evaluation column. Table III (end-to-end presets): each variant
        on the map type of ``ablation_dataset``."""
        from mrpp_agents.bench.presets import EVAL_WORLDS

        cells = []
        if "table2" in only:
            for m in preset.eval_map_types:
                cells += [
                    cls(table="table2", map_type=m, model=fixed)
                    for fixed in (EXPERT, *preset.rules)
                ]
            for m in preset.eval_map_types:
                for model in preset.closed_loop_models:
                    hops = preset.table2_hops if model != "cnn" else preset.hops[0]
                    variants = [{}]
                    if preset.edge_drop and model != "cnn":
                        variants.append({"drop_edges": True})
                    if preset.dagger is not None:
                        variants.append({"dagger": True})
                    for extra in variants:
                        cells.append(
                            cls(
                                table="table2",
                                map_type=m,
                                model=model,
                                hops=hops,
                                dataset=EVAL_WORLDS[m],
                                **extra,
                            )  # fmt: skip
                        )
        if "table3" in only and preset.head is None:  # frozen: variants are Table I heads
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
        if self.fixed:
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

    def eval_config(self, preset: Preset):
        """The env config of this column's evaluation worlds."""
        from mrpp_agents.bench.presets import EVAL_WORLDS
        from mrpp_env.datasets import dataset_config

        return dataset_config(EVAL_WORLDS[self.map_type], preset.env)

    def _episodes(self) -> str:
        from mrpp_agents.bench.paired import EPISODES_FILE

        return f"runs/{self.key}/{EPISODES_FILE}"

    def source_files(self, ctx: RunContext) -> list[Path]:
        return [ctx.root / self._episodes()]

    def from_sources(self, root: Path) -> dict[str, tuple[Any, str]]:
        def episodes(path: Path) -> dict[str, Any]:
            from mrpp_agents.bench.paired import load_episodes

            return {"summary": checks.closed_loop_values(path), "maps": len(load_episodes(path))}

        return checks.read_sources(root, [(self._episodes(), episodes)])

    def run(self, ctx: RunContext) -> RolloutRecord:
        from mrpp_agents.bench.paired import EPISODES_FILE, save_episodes
        from mrpp_agents.evaluation.closed_loop import evaluate
        from mrpp_agents.policies.protocol import NoCommunication
        from mrpp_agents.policies.registry import load_policy

        config = self.eval_config(ctx.preset)
        if self.fixed:
            policy, run_dir = self.model, self.model
        elif self.dagger:
            from mrpp_agents.bench.records.dagger import DaggerRecord

            cell = DaggerRecord(map_type=self.map_type, model=self.model, hops=self.hops,
                                dataset=self.dataset)  # fmt: skip
            rec = ctx.load(cell.key)
            if not isinstance(rec, DaggerRecord) or not rec.ok or rec.run_dir is None:
                raise RuntimeError(f"no finished DAgger run {cell.key}")
            best = ctx.root / rec.run_dir
            policy, run_dir = str(best), rec.run_dir
        else:
            best = self.best_run(ctx)
            policy = str(best)
            if self.drop_edges:
                policy = NoCommunication(load_policy(best))
            run_dir = str(best.relative_to(ctx.root))
        result = evaluate(
            policy,
            map_type=config.map_type,
            maps=ctx.preset.eval_maps,
            seed=0,
            safety=True,
            base_config=config,
            progress=False,
        )
        out = ctx.root / "runs" / self.key
        out.mkdir(parents=True, exist_ok=True)
        save_episodes(out / EPISODES_FILE, result.records)
        return self.finished(
            summary=Summary.from_json(result.summary), maps=ctx.preset.eval_maps, run_dir=run_dir
        )
