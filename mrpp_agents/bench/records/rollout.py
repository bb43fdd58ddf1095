"""Closed-loop cells: one policy inside the paper's safe sequential execution (or without
it) on the evaluation worlds of one map type — Table II, Table III's FT/SR columns, the
DAgger-gain comparison and the fine-tuning experiment's test worlds.

The policy is the expert, a rule baseline, the best seed of a training cell (optionally
with its edges dropped), a DAgger run (its ``best.pt`` or its last round), the
fine-tuning experiment's init (``bc``) or one of its runs (``finetuned``, ``seed``). A
cell names the cells whose runs it evaluates by their keys (:meth:`RolloutRecord.inputs`,
:mod:`.keys`); the harness hands their records over.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from mrpp_agents.bench.paired import EPISODES_FILE, load_episodes, save_episodes
from mrpp_agents.bench.protocol import EVAL_WORLDS
from mrpp_agents.bench.records import checks, keys
from mrpp_agents.bench.records.base import CellRecord, RunContext, best_by_validation
from mrpp_agents.bench.records.errors import RecordError
from mrpp_agents.bench.records.keys import (  # noqa: F401 (re-exported)
    BC,
    DAGGER,
    EXPERT,
    FINETUNED,
    FIXED_POLICIES,
    NO_EDGES,
)
from mrpp_agents.bench.records.summary import Estimate, Summary
from mrpp_env._util.validation import check_choice
from mrpp_env.datasets import dataset_config

if TYPE_CHECKING:
    from mrpp_agents.bench.presets import Preset
    from mrpp_env import EnvConfig

ROLLOUT_TABLES: tuple[str, ...] = ("table2", "table3", "finetune")


@dataclass(frozen=True, kw_only=True)
class RolloutRecord(CellRecord):
    """Evaluate ``model`` on the closed-loop maps of column ``map_type``.

    ``model`` is a fixed policy of :data:`FIXED_POLICIES`; in tables 2 / 3, a network
    whose best seed by validation accuracy among the training cells of (``dataset``,
    ``model``, ``hops``, ``variant``) is evaluated (``drop_edges``: with every
    communication link removed, :class:`~mrpp_agents.policies.protocol.NoCommunication`;
    the safety layer still sees its teammates), or with ``dagger`` the DAgger run from
    it (``last``: the run's last round, ``last.pt``, instead of its ``best.pt``); in the
    ``finetune`` table, ``bc`` (the experiment's init) or ``finetuned`` (the ``best.pt``
    of the run of training seed ``seed``). ``safety=False`` runs the policy without the
    safety layer (the expert always runs without it).

    Worlds: tables 2 / 3 draw them on the evaluation stream (seed ``preset.eval_seed``,
    0 by default) from the config of the data set :data:`~mrpp_agents.bench.protocol.
    EVAL_WORLDS` names for the column (the preset's ``EnvConfig`` with that data set's
    parameters), ``eval_maps`` of them (``DaggerGain.safety_off_maps`` without the safety
    layer; the expert of a DAgger-gain preset as many as the larger); the ``finetune``
    table draws ``test_maps`` worlds of ``test_seed`` from the preset's ``EnvConfig``
    with the experiment's map type (``mrpp evaluate``'s worlds).

    Key: :func:`.keys.rollout`. Results: ``summary``, ``maps`` and the evaluated
    ``run_dir`` (the policy's name or relative to the bench folder); the per-map records
    go to ``runs/<key>/episodes.npz`` for comparison cells.

    In the report: the ``rollout`` sections, row :attr:`row`, hops column :attr:`column`.
    Bound to (:mod:`.checks`): ``runs/<key>/episodes.npz`` (``summary`` values and
    ``maps``, recomputed from the per-map records).
    """

    kind: ClassVar[str] = "rollout"
    stage: ClassVar[int] = 4
    report_as: ClassVar[str] = "rollout"
    _decoders: ClassVar[dict] = {"summary": Summary.from_json}
    _written_when_set: ClassVar[dict] = {"last": False, "safety": True, "seed": None}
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
    last: bool = False
    safety: bool = True
    seed: int | None = None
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
        if self.last and not self.dagger:
            raise RecordError("RolloutRecord: last (a DAgger run's last round) needs dagger")
        if self.model == EXPERT and not self.safety:
            raise RecordError("RolloutRecord of the expert: it never runs in the safety layer")
        if self.table == "finetune":
            self._check_finetune()
        elif self.seed is not None:
            raise RecordError(f"RolloutRecord: seed names a fine-tuning run, not {self.table}")
        elif not self.fixed and (self.hops is None or self.dataset is None):
            raise RecordError(f"RolloutRecord of {self.model!r} needs hops and dataset")

    def _check_finetune(self) -> None:
        check_choice("RolloutRecord", "model", self.model, (BC, FINETUNED))
        if (self.seed is None) != (self.model == BC):
            raise RecordError(f"RolloutRecord of {self.model!r}: seed names the run of "
                              f"{FINETUNED!r}, got seed={self.seed!r}")  # fmt: skip
        extra = (self.hops, self.dataset, self.variant, self.drop_edges or None,
                 self.dagger or None)  # fmt: skip
        if any(x is not None for x in extra):
            raise RecordError("RolloutRecord of the finetune table: no hops, dataset, "
                              "variant, drop_edges or dagger")  # fmt: skip

    @property
    def fixed(self) -> bool:
        """A policy without a run to look up (the expert, a rule, the fine-tuning init)."""
        return self.model in FIXED_POLICIES or (self.table == "finetune" and self.model == BC)

    @property
    def name(self) -> str:
        return keys.model_name(self.model, self.variant)

    @property
    def key(self) -> str:
        return keys.rollout(self.table, self.map_type, self.model, self.hops, self.variant,
                            seed=self.seed, drop_edges=self.drop_edges, dagger=self.dagger,
                            last=self.last, safety=self.safety)  # fmt: skip

    @property
    def row(self) -> str:
        """The report row: the model (Table II), the variant (Table III) or the policy
        (``bc``, ``finetuned s{seed}``), with `` (dagger)``, `` (dagger, last)``,
        `` (no-edges)`` and ``safety off`` tags."""
        if self.table == "finetune":
            row = self.model if self.seed is None else f"{self.model} s{self.seed}"
        else:
            row = self.model if self.table == "table2" else (self.variant or "bbf-sbf")
        tags = []
        if self.dagger:
            tags.append(f"{DAGGER}, last" if self.last else DAGGER)
        elif self.drop_edges:
            tags.append(NO_EDGES)
        if not self.safety:
            tags.append("safety off")
        return f"{row} ({', '.join(tags)})" if tags else row

    @property
    def column(self) -> int | None:
        """The report's hops column (``None`` for the hop-independent expert and the
        fine-tuning experiment; CNN and the rules in 1)."""
        if self.model == EXPERT or self.table == "finetune":
            return None
        return 1 if self.model == "cnn" or self.fixed else self.hops

    def metric(self, name: str) -> Estimate | None:
        return None if self.summary is None else self.summary.get(name)

    @classmethod
    def plan(cls, preset: Preset, only: frozenset[str]) -> list[RolloutRecord]:
        """Table II: the expert, the rules and every closed-loop model (trained on the
        column's :data:`~mrpp_agents.bench.protocol.EVAL_WORLDS` data set, at
        ``table2_hops``; CNN at the first hops; with ``edge_drop`` each GNN also without
        its edges; with ``dagger`` its DAgger run; with ``dagger_gain`` also the DAgger
        run's last round (unless ``last="never"``) and BC and DAgger without the safety
        layer) per evaluation column. Table III (end-to-end presets): each variant on the
        map type of ``ablation_dataset``. ``finetune``: the init and every run."""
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
                    for extra in _table2_variants(preset, model):
                        cells.append(cls(table="table2", map_type=m, model=model, hops=hops,
                                         dataset=EVAL_WORLDS[m], **extra))  # fmt: skip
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
        if "finetune" in only and preset.finetune is not None:
            m = preset.finetune.map_type
            cells.append(cls(table="finetune", map_type=m, model=BC))
            cells += [cls(table="finetune", map_type=m, model=FINETUNED, seed=s)
                      for s in preset.finetune.seeds]  # fmt: skip
        return cells

    # ------------------------------------------------------------------ inputs

    def inputs(self, preset: Preset) -> tuple[str, ...]:
        """The cell whose run this cell evaluates: the DAgger run, the fine-tuning run,
        or the training cells (one per seed) whose best run it evaluates."""
        if self.fixed:
            return ()
        if self.table == "finetune":
            return (keys.finetune(self.seed),)
        if self.dagger:
            return (keys.dagger(self.map_type, self.model, self.hops),)
        table = "table1" if self.variant is None else "table3"
        return tuple(keys.train(table, self.dataset, self.model, self.hops, s, self.variant)
                     for s in preset.seeds)  # fmt: skip

    def best_run(self, ctx: RunContext) -> Path:
        """The run directory of the finished training cell with the best validation
        accuracy (``RuntimeError`` if none finished)."""
        best = best_by_validation(ctx.input(k) for k in self.inputs(ctx.preset))
        if best is None:
            raise RuntimeError(
                f"no finished training run for {self.dataset}/{self.name}/h{self.hops}"
            )
        return ctx.root / best.run_dir

    def _run_of(self, ctx: RunContext) -> tuple[Path, str]:
        """(run directory, relative name) of the DAgger / fine-tuning input."""
        key = self.inputs(ctx.preset)[0]
        rec = ctx.finished_input(key)
        if rec is None or getattr(rec, "run_dir", None) is None:
            raise RuntimeError(f"no finished run {key}")
        return ctx.root / rec.run_dir, rec.run_dir

    def policy(self, ctx: RunContext) -> tuple[Any, str]:
        """(what :func:`~mrpp_agents.evaluation.closed_loop.evaluate` runs, the
        ``run_dir`` result)."""
        # lazy: torch (the records import without it)
        from mrpp_agents.policies.protocol import NoCommunication
        from mrpp_agents.policies.registry import load_policy
        from mrpp_agents.runs.checkpoint import LAST_FILE

        if self.table == "finetune" and self.model == BC:
            return ctx.preset.finetune.init, ctx.preset.finetune.init
        if self.fixed:
            return self.model, self.model
        if self.dagger or self.table == "finetune":
            run, name = self._run_of(ctx)
            return (load_policy(run, which=LAST_FILE) if self.last else str(run)), name
        best = self.best_run(ctx)
        policy = NoCommunication(load_policy(best)) if self.drop_edges else str(best)
        return policy, str(best.relative_to(ctx.root))

    # ------------------------------------------------------------------ worlds

    def eval_config(self, preset: Preset) -> EnvConfig:
        """The env config of this column's evaluation worlds."""
        if self.table == "finetune":
            return preset.env.replace(map_type=self.map_type)
        return dataset_config(EVAL_WORLDS[self.map_type], preset.env)

    def eval_maps(self, preset: Preset) -> int:
        """How many evaluation worlds (class docstring)."""
        if self.table == "finetune":
            return preset.finetune.test_maps
        if not self.safety:
            return preset.safety_off_maps
        if self.model == EXPERT and preset.dagger_gain is not None:
            return max(preset.eval_maps, preset.safety_off_maps)
        return preset.eval_maps

    def eval_seed(self, preset: Preset) -> int:
        """The evaluation seed of the worlds (and of the summary's bootstrap)."""
        return preset.finetune.test_seed if self.table == "finetune" else preset.eval_seed

    def _episodes(self) -> str:
        return f"runs/{self.key}/{EPISODES_FILE}"

    def source_files(self, ctx: RunContext) -> list[Path]:
        return [ctx.root / self._episodes()]

    def from_sources(self, root: Path) -> dict[str, tuple[Any, str]]:
        def episodes(path: Path) -> dict[str, Any]:
            return {"summary": checks.closed_loop_values(path), "maps": len(load_episodes(path))}

        return checks.read_sources(root, [(self._episodes(), episodes)])

    def run(self, ctx: RunContext) -> RolloutRecord:
        from mrpp_agents.evaluation.closed_loop import evaluate  # lazy: torch

        config = self.eval_config(ctx.preset)
        policy, run_dir = self.policy(ctx)
        maps = self.eval_maps(ctx.preset)
        result = evaluate(
            policy,
            map_type=config.map_type,
            maps=maps,
            seed=self.eval_seed(ctx.preset),
            safety=self.safety,
            base_config=config,
            progress=False,
        )
        out = ctx.root / "runs" / self.key
        out.mkdir(parents=True, exist_ok=True)
        save_episodes(out / EPISODES_FILE, result.records)
        return self.finished(summary=Summary.from_json(result.summary), maps=maps,
                             run_dir=run_dir)  # fmt: skip


def _table2_variants(preset: Preset, model: str) -> list[dict[str, bool]]:
    """The Table II cells of one closed-loop model (module docstring), as field values."""
    variants: list[dict[str, bool]] = [{}]
    if preset.edge_drop and model != "cnn":
        variants.append({"drop_edges": True})
    if preset.dagger is not None:
        variants.append({"dagger": True})
    gain = preset.dagger_gain
    if gain is not None:
        if gain.last != "never":
            variants.append({"dagger": True, "last": True})
        variants += [{**v, "safety": False} for v in variants if not v.get("drop_edges")]
    return variants
