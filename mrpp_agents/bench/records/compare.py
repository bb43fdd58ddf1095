"""Comparison cells: a paired difference between two policies on the same test robots
(open loop, Tables I / III) or the same evaluation worlds (closed loop, Table II), with a
95 % interval (:mod:`mrpp_agents.bench.paired`).

A *subject* names one policy of a preset: ``"{model}-h{hops}"`` (a trained network at
``hops``; CNN at the preset's first hops), with ``-no-edges`` for it with every edge
dropped, ``"{variant}"`` for a Table III GeoGNN variant, or a rule / the expert by name.
Open-loop subjects pool every ok training seed (two-level bootstrap over seeds and
worlds); closed-loop subjects are the evaluated best-seed runs.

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
            its BC init
table3      end-to-end presets: every variant − ``none`` (the variant without the
            edge basis)
==========  ===========================================================================
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar

from mrpp_agents.bench.records import checks
from mrpp_agents.bench.records.base import CellRecord, RecordError, RunContext
from mrpp_agents.bench.records.rollout import DAGGER, FIXED_POLICIES, NO_EDGES, RolloutRecord
from mrpp_agents.bench.records.rule import RuleRecord
from mrpp_agents.bench.records.summary import Summary
from mrpp_agents.bench.records.train import TrainRecord
from mrpp_env._util.validation import check_choice

if TYPE_CHECKING:
    from mrpp_agents.bench.presets import Preset

COMPARE_TABLES: tuple[str, ...] = ("table1", "table2", "table3")
SAFE_RULE = "greedy-safe"


def subject(model: str, hops: int | None = None, drop_edges: bool = False,
            dagger: bool = False) -> str:  # fmt: skip
    """The subject name of a policy (module docstring)."""
    if hops is None:
        return model
    name = f"{model}-h{hops}"
    if dagger:
        return f"{name}-{DAGGER}"
    return f"{name}-{NO_EDGES}" if drop_edges else name


def _parse_all(name: str) -> tuple[str, int | None, bool, bool]:
    """(model, hops, drop_edges, dagger) of a subject name."""
    drop = name.endswith(f"-{NO_EDGES}")
    dag = name.endswith(f"-{DAGGER}")
    if drop:
        name = name[: -len(NO_EDGES) - 1]
    elif dag:
        name = name[: -len(DAGGER) - 1]
    model, sep, hops = name.rpartition("-h")
    if sep and hops.isdigit():
        return model, int(hops), drop, dag
    return name, None, drop, dag


def _parse(name: str) -> tuple[str, int | None, bool]:
    """(model, hops, drop_edges) of a subject name."""
    model, hops, drop, _ = _parse_all(name)
    return model, hops, drop


@dataclass(frozen=True, kw_only=True)
class CompareRecord(CellRecord):
    """``candidate − baseline`` on ``where`` (a data set for tables 1 / 3, an evaluation
    column for table 2).

    Key: ``compare/{table}/{where}/{candidate}--vs--{baseline}``. Results: ``diff`` (every
    metric's difference with its interval), ``seeds`` (training seeds pooled on each
    side, open loop) and ``maps`` (closed loop).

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
        return f"compare/{self.table}/{self.where}/{self.candidate}--vs--{self.baseline}"

    @property
    def open_loop(self) -> bool:
        return self.table != "table2"

    @classmethod
    def plan(cls, preset: Preset, only: frozenset[str]) -> list[CompareRecord]:
        cells: list[CompareRecord] = []

        def pairs(hops_list: tuple[int, ...], models: tuple[str, ...]) -> list[tuple[str, str]]:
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

        def variant_pairs() -> list[tuple[str, str]]:
            """Frozen-encoder heads: each GeoGNN variant − GeoGNN, − CNN and − ``none``;
            GeoGNN − every other GNN (all heads read the same features)."""
            out = []
            cnn = subject("cnn", preset.hops[0]) if "cnn" in preset.models else None
            for hops in preset.hops:
                full = subject("geognn", hops)
                if preset.head_variants and "geognn" in preset.models:
                    out += [
                        (full, subject(m, hops))
                        for m in preset.models
                        if m not in ("cnn", "geognn")
                    ]
                for v in preset.head_variants:
                    out.append((subject(f"geognn-{v}", hops), full))
                    if cnn is not None:
                        out.append((subject(f"geognn-{v}", hops), cnn))
                    if v != "none" and "none" in preset.head_variants:
                        out.append((subject(f"geognn-{v}", hops), subject("geognn-none", hops)))
            return out

        if only & {"table1", "table2"}:
            for ds in preset.datasets:
                cells += [
                    cls(table="table1", where=ds, candidate=c, baseline=b)
                    for c, b in pairs(preset.hops, preset.models) + variant_pairs()
                ]
        if "table2" in only:
            for column in preset.eval_map_types:
                for c, b in pairs((preset.table2_hops,), preset.closed_loop_models):
                    if c.endswith(NO_EDGES) and not preset.edge_drop:
                        continue
                    cells.append(cls(table="table2", where=column, candidate=c, baseline=b))
                if preset.dagger is not None:  # DAgger − its BC init, per model
                    for model in preset.closed_loop_models:
                        hops = preset.table2_hops if model != "cnn" else preset.hops[0]
                        cells.append(cls(table="table2", where=column,
                                         candidate=subject(model, hops, dagger=True),
                                         baseline=subject(model, hops)))  # fmt: skip
        if "table3" in only and "none" in preset.ablation_variants and preset.head is None:
            cells += [
                cls(table="table3", where=preset.ablation_dataset, candidate=v, baseline="none")
                for v in preset.ablation_variants
                if v != "none"
            ]
        return cells

    # ------------------------------------------------------------------ running

    def _open_loop_files(self, ctx: RunContext, name: str) -> tuple[list, list[int]]:
        """The prediction files of subject ``name`` (one per ok seed) and their seeds."""
        from mrpp_agents.bench.paired import PREDICTIONS_FILE, PREDICTIONS_NO_EDGES_FILE

        model, hops, drop = _parse(name)
        filename = PREDICTIONS_NO_EDGES_FILE if drop else PREDICTIONS_FILE
        if model in FIXED_POLICIES:
            cells = [RuleRecord(dataset=self.where, rule=model)]
        elif self.table == "table3":
            cells = [
                TrainRecord(
                    table="table3",
                    dataset=self.where,
                    model="geognn",
                    hops=ctx.preset.ablation_hops,
                    seed=s,
                    variant=model,
                )
                for s in ctx.preset.seeds
            ]
        else:
            cells = [
                TrainRecord(table="table1", dataset=self.where, model=model, hops=hops, seed=s)
                for s in ctx.preset.seeds
            ]
        files, seeds = [], []
        for cell in cells:
            rec = ctx.load(cell.key)
            if rec is not None and rec.ok and rec.run_dir is not None:
                path = ctx.root / rec.run_dir / filename
                if path.is_file():
                    files.append(path)
                    seeds.append(int(getattr(rec, "seed", 0)))
        if not files:
            raise RuntimeError(f"no finished predictions of {name!r} on {self.where}")
        return files, seeds

    def _episodes_file(self, ctx: RunContext, name: str):
        from mrpp_agents.bench.paired import EPISODES_FILE
        from mrpp_agents.bench.presets import EVAL_WORLDS

        model, hops, drop, dag = _parse_all(name)
        if model in FIXED_POLICIES:
            cell = RolloutRecord(table="table2", map_type=self.where, model=model)
        else:
            cell = RolloutRecord(
                table="table2",
                map_type=self.where,
                model=model,
                hops=hops,
                dataset=EVAL_WORLDS[self.where],
                drop_edges=drop,
                dagger=dag,
            )
        rec = ctx.load(cell.key)
        path = ctx.root / "runs" / cell.key / EPISODES_FILE
        if rec is None or not rec.ok or not path.is_file():
            raise RuntimeError(f"no finished closed-loop run of {name!r} on {self.where}")
        return path

    def source_files(self, ctx: RunContext) -> list[Path]:
        """Both sides' prediction files (open loop) or episode files (closed loop)."""
        if self.open_loop:
            return [f for s in (self.baseline, self.candidate)
                    for f in self._open_loop_files(ctx, s)[0]]  # fmt: skip
        return [self._episodes_file(ctx, s) for s in (self.baseline, self.candidate)]

    def run(self, ctx: RunContext) -> CompareRecord:
        from mrpp_agents.bench import paired

        if self.open_loop:
            base_files, base_seeds = self._open_loop_files(ctx, self.baseline)
            cand_files, cand_seeds = self._open_loop_files(ctx, self.candidate)
            diff = paired.open_loop_difference(
                [paired.load_predictions(f) for f in base_files],
                [paired.load_predictions(f) for f in cand_files],
            )
            return self.finished(diff=Summary.from_json(diff), seeds=tuple(cand_seeds))
        base = paired.load_episodes(self._episodes_file(ctx, self.baseline))
        cand = paired.load_episodes(self._episodes_file(ctx, self.candidate))
        if len(base) != len(cand):
            raise RecordError(f"{self.key}: {len(base)} and {len(cand)} maps do not pair up")
        diff = paired.closed_loop_difference(base, cand)
        return self.finished(diff=Summary.from_json(diff), maps=len(base))
