"""Comparison cells: a paired difference between two policies on the same test robots
(open loop, Tables I / III) or the same evaluation worlds (closed loop: Table II, the
fine-tuning experiment), with a 95 % interval (:mod:`mrpp_agents.bench.paired`, the
two-level bootstrap of :mod:`mrpp_agents.bench.bootstrap`).

A *subject* names one policy of a preset (:func:`.keys.subject`): ``"{model}-h{hops}"``
(a trained network at ``hops``; CNN at the preset's first hops), with ``-no-edges`` for
it with every edge dropped, ``-dagger`` / ``-dagger-last`` for its DAgger run and
``-safety-off`` without the safety layer, ``"{variant}"`` for a Table III GeoGNN
variant, a rule / the expert by name; in the fine-tuning experiment ``bc`` (the init),
``s{seed}`` (one run) and ``finetuned`` (every run, one side of several seeds).
Open-loop subjects pool every ok training seed (two-level bootstrap over seeds and
worlds); closed-loop subjects are the evaluated cells (a Table II network: its best
seed). A comparison declares the cells of both sides as its inputs
(:meth:`CompareRecord.inputs`).

Planned comparisons (every GNN at every planned hops):

==========  ===========================================================================
table       candidate − baseline
==========  ===========================================================================
table1      every network − ``greedy-safe``; every GNN − CNN; every GNN (no edges) −
            the same GNN (the edge-drop ablation)
table1      frozen-encoder presets, each GeoGNN head variant ``v``: ``geognn-v`` −
            GeoGNN, − CNN, and − ``geognn-none`` (``v`` ≠ ``none``); GeoGNN − every
            other GNN
table2      the same three families, in closed loop, per evaluation column, for the
            preset's closed-loop models; with a ``dagger`` config also every DAgger run −
            its BC init; with ``dagger_gain`` also the last round − BC and both without
            the safety layer
table3      end-to-end presets: every variant − ``none`` (the variant without the
            edge basis)
finetune    each run ``s{seed}`` − ``bc``, and ``finetuned`` (the mean over the runs) −
            ``bc``: the recipe's gain, with the training seeds resampled
==========  ===========================================================================

Bootstrap generator seeds: open loop 0; Table II the preset's ``eval_seed`` (0 unless
set); the fine-tuning experiment's per-run comparisons its ``test_seed`` (as ``mrpp
evaluate``'s paired intervals) and the recipe's gain 0 (as the experiment always did).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar

from mrpp_agents.bench import paired
from mrpp_agents.bench.records import checks, keys
from mrpp_agents.bench.records.base import CellRecord, RunContext
from mrpp_agents.bench.records.errors import RecordError
from mrpp_agents.bench.records.keys import (
    BC,
    FINETUNED,
    FIXED_POLICIES,
    NO_EDGES,
    Subject,
    parse_subject,
    subject,
)
from mrpp_agents.bench.records.summary import Summary
from mrpp_env._util.validation import check_choice

if TYPE_CHECKING:
    from mrpp_agents.bench.presets import Preset

COMPARE_TABLES: tuple[str, ...] = ("table1", "table2", "table3", "finetune")
CLOSED_LOOP_TABLES: tuple[str, ...] = ("table2", "finetune")
SAFE_RULE = "greedy-safe"


@dataclass(frozen=True, kw_only=True)
class CompareRecord(CellRecord):
    """``candidate − baseline`` on ``where`` (a data set for tables 1 / 3, an evaluation
    column for table 2 and the fine-tuning experiment).

    Key: ``compare/{table}/{where}/{candidate}--vs--{baseline}``. Results: ``diff`` (every
    metric's difference with its interval), ``seeds`` (training seeds pooled on the
    candidate side: open loop, or the fine-tuning runs) and ``maps`` (closed loop).

    In the report: the ``compare`` section (its row is the pair, its column the table).
    Bound to (:mod:`.checks`): the SHA-256 of both sides' prediction or episode files.
    """

    kind: ClassVar[str] = "compare"
    stage: ClassVar[int] = 5
    report_as: ClassVar[str] = "compare"
    _decoders: ClassVar[dict] = {"diff": Summary.from_json}
    results: ClassVar[dict] = {
        "diff": checks.summary(difference=True),
        "seeds": checks.integers(required=False),
        "maps": checks.count(required=False),
    }

    table: str
    where: str
    candidate: str
    baseline: str
    diff: Summary | None = None
    seeds: tuple[int, ...] = ()
    maps: int | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        check_choice("CompareRecord", "table", self.table, COMPARE_TABLES)

    @property
    def key(self) -> str:
        return keys.compare(self.table, self.where, self.candidate, self.baseline)

    @property
    def open_loop(self) -> bool:
        return self.table not in CLOSED_LOOP_TABLES

    @classmethod
    def plan(cls, preset: Preset, only: frozenset[str]) -> list[CompareRecord]:
        cells: list[CompareRecord] = []
        if only & {"table1", "table2"}:
            for ds in preset.datasets:
                cells += [
                    cls(table="table1", where=ds, candidate=c, baseline=b)
                    for c, b in _pairs(preset, preset.hops, preset.models) + _variant_pairs(preset)
                ]
        if "table2" in only:
            for column in preset.eval_map_types:
                for c, b in _pairs(preset, (preset.table2_hops,), preset.closed_loop_models):
                    if c.endswith(NO_EDGES) and not preset.edge_drop:
                        continue
                    cells.append(cls(table="table2", where=column, candidate=c, baseline=b))
                cells += [cls(table="table2", where=column, candidate=c, baseline=b)
                          for c, b in _dagger_pairs(preset)]  # fmt: skip
        if "table3" in only and "none" in preset.ablation_variants and preset.head is None:
            cells += [
                cls(table="table3", where=preset.ablation_dataset, candidate=v, baseline="none")
                for v in preset.ablation_variants
                if v != "none"
            ]
        if "finetune" in only and preset.finetune is not None:
            m = preset.finetune.map_type
            cells += [cls(table="finetune", where=m, candidate=f"s{s}", baseline=BC)
                      for s in preset.finetune.seeds]  # fmt: skip
            cells.append(cls(table="finetune", where=m, candidate=FINETUNED, baseline=BC))
        return cells

    # ------------------------------------------------------------------ inputs

    def side(self, preset: Preset, name: str) -> list[str]:
        """The keys of the cells of subject ``name``: one per training seed (open loop;
        the fine-tuning runs), else the one closed-loop cell."""
        s = parse_subject(name)
        if self.table == "finetune":
            seeds = preset.finetune.seeds if s.seed is None else (s.seed,)
            model, seeds = (BC, (None,)) if s.model == BC else (FINETUNED, seeds)
            return [keys.rollout("finetune", self.where, model, seed=x, safety=s.safety)
                    for x in seeds]  # fmt: skip
        if self.table == "table2":
            return [_rollout_key(self.where, s)]
        if s.model in FIXED_POLICIES:
            return [keys.rule(self.where, s.model)]
        if self.table == "table3":
            return [keys.train("table3", self.where, "geognn", preset.ablation_hops, seed,
                               s.model) for seed in preset.seeds]  # fmt: skip
        return [keys.train("table1", self.where, s.model, s.hops, seed) for seed in preset.seeds]

    def inputs(self, preset: Preset) -> tuple[str, ...]:
        """Both sides' cells (:meth:`side`), baseline first."""
        return (*self.side(preset, self.baseline), *self.side(preset, self.candidate))

    # ------------------------------------------------------------------ running

    def _open_loop_files(self, ctx: RunContext, name: str) -> tuple[list[Path], list[int]]:
        """The prediction files of subject ``name`` (one per ok seed) and their seeds."""
        filename = (
            paired.PREDICTIONS_NO_EDGES_FILE
            if parse_subject(name).drop_edges
            else paired.PREDICTIONS_FILE
        )
        files, seeds = [], []
        for key in self.side(ctx.preset, name):
            rec = ctx.finished_input(key)
            if rec is not None and getattr(rec, "run_dir", None) is not None:
                path = ctx.root / rec.run_dir / filename
                if path.is_file():
                    files.append(path)
                    seeds.append(int(getattr(rec, "seed", 0)))
        if not files:
            raise RuntimeError(f"no finished predictions of {name!r} on {self.where}")
        return files, seeds

    def _episodes_files(self, ctx: RunContext, name: str) -> list[Path]:
        """The episode files of subject ``name``: every one of its cells must be done."""
        files = []
        for key in self.side(ctx.preset, name):
            path = ctx.root / "runs" / key / paired.EPISODES_FILE
            if ctx.finished_input(key) is None or not path.is_file():
                raise RuntimeError(f"no finished closed-loop run of {name!r} on {self.where}")
            files.append(path)
        return files

    def source_files(self, ctx: RunContext) -> list[Path]:
        """Both sides' prediction files (open loop) or episode files (closed loop)."""
        sides = (self.baseline, self.candidate)
        if self.open_loop:
            return [f for s in sides for f in self._open_loop_files(ctx, s)[0]]
        return [f for s in sides for f in self._episodes_files(ctx, s)]

    def bootstrap_seed(self, preset: Preset) -> int:
        """The generator seed of a closed-loop comparison's bootstrap (module docstring)."""
        if self.table == "finetune":
            return 0 if parse_subject(self.candidate).seed is None else preset.finetune.test_seed
        return preset.eval_seed

    def run(self, ctx: RunContext) -> CompareRecord:
        if self.open_loop:
            base_files, base_seeds = self._open_loop_files(ctx, self.baseline)
            cand_files, cand_seeds = self._open_loop_files(ctx, self.candidate)
            diff = paired.open_loop_difference(
                [paired.load_predictions(f) for f in base_files],
                [paired.load_predictions(f) for f in cand_files],
            )
            return self.finished(diff=Summary.from_json(diff), seeds=tuple(cand_seeds))
        base = [paired.load_episodes(f) for f in self._episodes_files(ctx, self.baseline)]
        cand = [paired.load_episodes(f) for f in self._episodes_files(ctx, self.candidate)]
        if len({len(x) for x in (*base, *cand)}) != 1:
            raise RecordError(f"{self.key}: {len(base[0])} and {len(cand[0])} maps do not pair up")
        diff = paired.closed_loop_difference(base, cand, seed=self.bootstrap_seed(ctx.preset))
        seeds = ()
        if self.table == "finetune":
            seeds = tuple(ctx.preset.finetune.seeds) if self.candidate == FINETUNED else (
                parse_subject(self.candidate).seed,)  # fmt: skip
        return self.finished(diff=Summary.from_json(diff), maps=len(base[0]), seeds=seeds)


def _rollout_key(column: str, s: Subject) -> str:
    """The Table II closed-loop cell of subject ``s`` on ``column``."""
    if s.model in FIXED_POLICIES:
        return keys.rollout("table2", column, s.model, safety=s.safety)
    return keys.rollout("table2", column, s.model, s.hops, drop_edges=s.drop_edges,
                        dagger=s.dagger, last=s.last, safety=s.safety)  # fmt: skip


def _pairs(
    preset: Preset, hops_list: tuple[int, ...], models: tuple[str, ...]
) -> list[tuple[str, str]]:
    """Every network − ``greedy-safe``; every GNN − CNN and (no edges) − itself."""
    cnn = subject("cnn", preset.hops[0]) if "cnn" in models else None
    out = []
    for model in models:
        for hops in (preset.hops[0],) if model == "cnn" else hops_list:
            name = subject(model, hops)
            if SAFE_RULE in preset.rules:
                out.append((name, SAFE_RULE))
            if model != "cnn":
                if cnn is not None:
                    out.append((name, cnn))
                out.append((subject(model, hops, drop_edges=True), name))
    return out


def _variant_pairs(preset: Preset) -> list[tuple[str, str]]:
    """Frozen-encoder heads: each GeoGNN variant − GeoGNN, − CNN and − ``none``;
    GeoGNN − every other GNN (all heads read the same features)."""
    out = []
    cnn = subject("cnn", preset.hops[0]) if "cnn" in preset.models else None
    for hops in preset.hops:
        full = subject("geognn", hops)
        if preset.head_variants and "geognn" in preset.models:
            out += [(full, subject(m, hops)) for m in preset.models if m not in ("cnn", "geognn")]
        for v in preset.head_variants:
            out.append((subject(f"geognn-{v}", hops), full))
            if cnn is not None:
                out.append((subject(f"geognn-{v}", hops), cnn))
            if v != "none" and "none" in preset.head_variants:
                out.append((subject(f"geognn-{v}", hops), subject("geognn-none", hops)))
    return out


def _dagger_pairs(preset: Preset) -> list[tuple[str, str]]:
    """DAgger − its BC init per closed-loop model; with ``dagger_gain`` also the last
    round − BC, and both without the safety layer."""
    if preset.dagger is None:
        return []
    gain = preset.dagger_gain
    out = []
    for model in preset.closed_loop_models:
        hops = preset.table2_hops if model != "cnn" else preset.hops[0]
        for safety in (True,) if gain is None else (True, False):
            bc = subject(model, hops, safety=safety)
            out.append((subject(model, hops, dagger=True, safety=safety), bc))
            if gain is not None and gain.last != "never":
                out.append((subject(model, hops, dagger=True, last=True, safety=safety), bc))
    return out
