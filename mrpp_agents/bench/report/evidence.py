"""The report's evidence sections: tie-aware accuracy and regret, the information ceiling
of each data set, and every paired comparison with its interval and verdict.

A verdict follows from the 95 % interval of a difference only: **better** (the interval
is above 0; below for regret, flowtime and makespan), **worse** (the other side), or
**no difference shown** (it contains 0). A learned policy that does not beat
``greedy-safe`` is listed by name.
"""

from __future__ import annotations

from typing import Any

from mrpp_agents.bench import paper_numbers as paper
from mrpp_agents.bench.records import CompareRecord, Summary
from mrpp_agents.bench.records.compare import SAFE_RULE
from mrpp_agents.bench.records.keys import parse_subject
from mrpp_agents.bench.records.rollout import NO_EDGES
from mrpp_agents.bench.report.collect import DASH, Collected, ordered
from mrpp_agents.bench.report.format import Footnotes, md_table
from mrpp_agents.bench.report.tables import model_name

LOWER_IS_BETTER = frozenset(
    {"regret_m", "flowtime_increase_success", "flowtime_increase_common", "makespan"}
)
"""Metrics whose decrease is an improvement."""


def subject_name(name: str) -> str:
    """A subject (``geognn-h2-no-edges``) in the paper's words (``GeoGNN h2, no edges``;
    a DAgger run: ``GeoGNN h2, DAgger``, its last round ``GeoGNN h2, DAgger (last)``;
    ``, safety off`` appended without the safety layer)."""
    s = parse_subject(name)
    model, hops = s.model, s.hops
    if s.seed is not None:  # one fine-tuning run
        return f"fine-tuned s{s.seed}"
    base, _, variant = model.partition("-")
    if base in paper.PAPER_MODEL_NAMES and variant:  # a GeoGNN head variant: geognn-none
        text = f"{paper.PAPER_MODEL_NAMES[base]} ({variant})"
    else:
        text = paper.PAPER_MODEL_NAMES.get(model, paper.PAPER_VARIANT_NAMES.get(model, model))
    if hops is not None:
        text += f" h{hops}"
    if s.dagger:
        text += ", DAgger (last)" if s.last else ", DAgger"
    elif s.drop_edges:
        text += ", no edges"
    return text if s.safety else f"{text}, safety off"


def verdict(metric: str, low: float | None, high: float | None) -> str:
    """The verdict of a difference interval (module docstring)."""
    if low is None or high is None:
        return DASH
    if low > 0 or high < 0:
        up = low > 0
        return "better" if up != (metric in LOWER_IS_BETTER) else "worse"
    return "no difference shown"


def diff_text(summary: Summary | None, metric: str, percent: bool = False) -> str:
    e = summary.get(metric) if summary is not None else None
    if e is None:
        return DASH
    scale, digits = (100.0, 1) if percent else (1.0, 1 if metric == "makespan" else 3)
    lo = "?" if e.ci_low is None else f"{scale * e.ci_low:+.{digits}f}"
    hi = "?" if e.ci_high is None else f"{scale * e.ci_high:+.{digits}f}"
    return f"{scale * e.value:+.{digits}f} [{lo}, {hi}]"


def value_text(summary: Summary | None, metric: str, digits: int = 3) -> str:
    e = summary.get(metric) if summary is not None else None
    if e is None:
        return DASH
    if e.ci_low is None or e.ci_high is None:
        return f"{e.value:.{digits}f}"
    return f"{e.value:.{digits}f} [{e.ci_low:.{digits}f}, {e.ci_high:.{digits}f}]"


def _comparisons(col: Collected, table: str) -> list[CompareRecord]:
    return [r for r in col.compare if isinstance(r, CompareRecord) and r.table == table and r.ok]


def _find(col: Collected, table: str, where: str, cand: str, base: str) -> CompareRecord | None:
    return next(
        (
            r
            for r in _comparisons(col, table)
            if r.where == where and r.candidate == cand and r.baseline == base
        ),
        None,
    )


# --------------------------------------------------------------------------- Table I b


def open_loop_md(col: Collected, notes: Footnotes) -> list[str]:
    """Per data set and network (best seed by validation): accuracy, accuracy within
    2 cm, regret, the edge-drop difference and the paired differences against the CNN
    and ``greedy-safe`` (pooled over seeds)."""
    t1 = col.table("accuracy", "table1")
    if not any(g.ok and getattr(g.ok[0], "test", None) is not None for g in t1.values()):
        return []
    datasets = ordered(paper.DATASETS, [k[0] for k in t1])
    lines = [
        "## Table I b — tie-aware accuracy, regret, edge drop and the rule baseline",
        "",
        "Open loop on each data set's test split, every live robot: accuracy, accuracy "
        "within 2 cm (the predicted move costs at most 2 cm more than the expert's), mean "
        "regret in metres; 95 % intervals over test worlds, the best seed by validation. "
        "Δ columns: paired differences on the same robots (two-level bootstrap over seeds "
        "and worlds when several seeds ran); *no edges*: the same network with every edge "
        "dropped at test time.",
        "",
    ]
    rows = []
    for ds in datasets:
        for (d, model, _column), g in sorted(t1.items(), key=lambda kv: str(kv[0])):
            if d != ds or not g.ok:
                continue
            best = max(g.ok, key=lambda r: r.val_accuracy if r.val_accuracy is not None else -1)
            test = getattr(best, "test", None)
            if test is None:
                continue
            if type(best).kind == "encoder":  # the end-to-end CNN of the frozen protocol
                name, label = model, model_name(model)
            elif getattr(best, "hops", None) is None:  # a rule
                name = label = model
            else:
                name = f"{getattr(best, 'name', model)}-h{best.hops}"
                label = subject_name(name)
            drop = _find(col, "table1", ds, f"{name}-{NO_EDGES}", name)
            vs_cnn = _find(col, "table1", ds, name, f"cnn-h{_cnn_hops(col)}")
            vs_rule = _find(col, "table1", ds, name, SAFE_RULE)
            rows.append(
                [
                    ds,
                    label,
                    value_text(test, "accuracy"),
                    value_text(test, "accuracy_2cm"),
                    value_text(test, "regret_m", 3),
                    value_text(getattr(best, "test_no_edges", None), "accuracy"),
                    diff_text(drop.diff if drop else None, "accuracy", True),
                    diff_text(vs_cnn.diff if vs_cnn else None, "accuracy", True),
                    diff_text(vs_rule.diff if vs_rule else None, "accuracy", True),
                ]
            )
    lines += md_table(
        [
            "data set",
            "policy",
            "accuracy",
            "within 2 cm",
            "regret (m)",
            "accuracy, no edges",
            "Δ no edges (pts)",
            "Δ vs CNN (pts)",
            f"Δ vs {SAFE_RULE} (pts)",
        ],
        rows,
    )
    return [*lines, ""]


def _cnn_hops(col: Collected) -> int:
    preset = col.results.preset
    return preset.hops[0] if preset is not None else 1


# --------------------------------------------------------------------------- ceilings


def ceiling_md(col: Collected, notes: Footnotes) -> list[str]:
    """The information ceiling of each data set (:mod:`mrpp_env.datasets.ceiling`)."""
    data = [r for r in col.data if r.ok and getattr(r, "ceiling", None) is not None]
    if not data:
        return []
    conditions = [f"{k}/{g}" for g in ("observed", "exact") for k in ("own", "1-hop", "2-hop")]
    conditions += ["full/observed"]
    lines = [
        "## Information ceiling of each data set",
        "",
        "Share of the expert's test labels that the same planner recovers knowing only the "
        "obstacles the robot's own lidar hits (*own*), plus its 1-hop / 2-hop neighbours' "
        "(what a CNN / 1-hop / 2-hop policy can reach at most), or the whole map, with the "
        "goal as the policy's local map gives it (*observed*) or the exact goal; 95 % "
        "intervals over worlds. *Headroom*: 1-hop − own (observed goal), paired: the most "
        "that one hop of communication can add.",
        "",
    ]
    rows = []
    for r in sorted(data, key=lambda r: ordered(paper.DATASETS, [r.dataset])):
        c = r.ceiling
        row = [r.dataset, str(c.labels)]
        row += [value_text(c.get(k), "accuracy") for k in conditions]
        row.append(diff_text(c.headroom, "1-hop/observed", True))
        rows.append(row)
    lines += md_table(["data set", "labels", *conditions, "headroom (pts)"], rows)
    return [*lines, ""]


# --------------------------------------------------------------------------- comparisons

OPEN_COLUMNS: tuple[tuple[str, bool], ...] = (
    ("accuracy", True),
    ("accuracy_2cm", True),
    ("regret_m", False),
)
CLOSED_COLUMNS: tuple[tuple[str, bool], ...] = (
    ("success_rate", True),
    ("all_success_rate", True),
    ("flowtime_increase_success", True),
    ("flowtime_increase_common", True),
    ("makespan", False),
)
COLUMN_NAMES: dict[str, str] = {
    "accuracy": "Δ accuracy",
    "accuracy_2cm": "Δ within 2 cm",
    "regret_m": "Δ regret (m)",
    "success_rate": "Δ SR",
    "all_success_rate": "Δ all home",
    "flowtime_increase_success": "Δ FT (reached)",
    "flowtime_increase_common": "Δ FT (common)",
    "makespan": "Δ makespan",
}


def comparisons_md(col: Collected, notes: Footnotes) -> list[str]:
    """Every paired comparison, a verdict per pair, and who does not beat greedy-safe."""
    lines: list[str] = []
    for table, columns, lead, title in (
        ("table1", OPEN_COLUMNS, "accuracy", "open loop, Table I data sets"),
        ("table3", OPEN_COLUMNS, "accuracy", "open loop, Table III ablation vs w.o. Nghb"),
        ("table2", CLOSED_COLUMNS, "success_rate", "closed loop, Table II worlds"),
    ):
        recs = _comparisons(col, table)
        if not recs:
            continue
        lines += [
            f"## Paired comparisons — {title}",
            "",
            "Candidate − baseline with its 95 % interval (accuracy, SR and FT in points, "
            "regret in m, makespan in steps); the verdict reads the interval of the first "
            f"metric ({lead}). FT (common): over the robots both policies brought home.",
            "",
        ]
        rows = []
        for r in sorted(recs, key=lambda r: (ordered(paper.DATASETS, [r.where]), r.key)):
            e = r.diff.get(lead) if r.diff else None
            row = [r.where, subject_name(r.candidate), subject_name(r.baseline)]
            row += [diff_text(r.diff, m, pct) for m, pct in columns]
            row.append(verdict(lead, e.ci_low if e else None, e.ci_high if e else None))
            row.append(str(len(r.seeds)) if r.open_loop else str(r.maps or DASH))
            rows.append(row)
        header = ["where", "candidate", "baseline", *(COLUMN_NAMES[m] for m, _ in columns)]
        header.append("verdict")
        header.append("seeds" if table != "table2" else "maps")
        lines += md_table(header, rows)
        lines.append("")
    lines += _rule_verdicts(col)
    return lines


def _rule_verdicts(col: Collected) -> list[str]:
    """The learned policies that do not beat ``greedy-safe``, by name (DESIGN.md §6)."""
    out: list[str] = []
    for table, metric, what in (
        ("table1", "accuracy", "accuracy"),
        ("table2", "success_rate", "closed-loop success rate"),
    ):
        losers = []
        for r in _comparisons(col, table):
            if r.baseline != SAFE_RULE or r.candidate.endswith(NO_EDGES):
                continue
            e = r.diff.get(metric) if r.diff else None
            if e is None or verdict(metric, e.ci_low, e.ci_high) != "better":
                losers.append(
                    f"{subject_name(r.candidate)} on {r.where} ({diff_text(r.diff, metric, True)})"
                )
        if losers:
            out += [
                f"**Does not beat `{SAFE_RULE}` on {what}** (difference in points [95 % CI]): "
                + "; ".join(losers)
                + ".",
                "",
            ]
    return out


__all__: list[Any] = ["ceiling_md", "comparisons_md", "open_loop_md", "verdict"]
