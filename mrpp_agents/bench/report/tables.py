"""Renderers of Tables I–III, laid out like the paper's, every cell ``ours (paper)``.

Conventions:

* **Table I / III protocol.** The paper reports the best of 5 runs, so a cell with
  several seeds shows the **maximum test accuracy over its ok seeds**; the detail table
  gives mean ± standard deviation and [min–max] over seeds. Failed seeds of a cell that
  still has ok seeds add a footnote mark to the value.
* **Missing cells** (not run) print ``—``; a cell whose every seed failed prints
  ``failed [Fn]``.
* **FT** compares the paper's FT with our ``flowtime_increase_success`` (robots that
  reached their goal); ``flowtime_increase_all`` is in the Table II detail table (see
  :mod:`mrpp_agents.bench.paper_numbers` for the ambiguity). FT is printed in percent
  as in the paper; accuracy and SR as fractions.
* **Table II with several seeds** (the harness runs one per cell): the value is the
  mean over seeds and the CI the envelope of the seeds' CIs.
* **Table III fallback.** When no ``table3`` cell holds the full model (``bbf-sbf``), or
  closed-loop numbers for a variant are absent, the full model's accuracy is taken from
  Table I's GeoGNN cell (same data set and hops) and its FT/SR from Table II's GeoGNN
  cell (same map type and hops); such values carry a ``‡``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from mrpp_agents.bench import paper_numbers as paper
from mrpp_agents.bench.records import EXPERT
from mrpp_agents.bench.report.collect import DASH, Collected, Group, SeedStats, ordered
from mrpp_agents.bench.report.format import Footnotes, fmt, md_table, pair

FALLBACK_MARK = "‡"
"""Marks a Table III value taken from the Table I/II run of the same configuration."""


def paper_order(key: tuple, orders: tuple[Sequence, ...]) -> tuple:
    """Sort key: each field's position in its display order (unknown ones last)."""
    return tuple((o.index(x), "") if x in o else (len(o), str(x)) for x, o in zip(key, orders))


def _sort_key(key: tuple) -> tuple:
    return tuple((0, x) if isinstance(x, int) else (1, str(x)) for x in key)


def model_name(model: str) -> str:
    """The paper's name of a row (``geognn (no-edges)`` → ``GeoGNN (no edges)``)."""
    base, sep, rest = model.partition(" (")
    name = paper.PAPER_MODEL_NAMES.get(base, base)
    return f"{name} ({rest.replace('-', ' ')}" if sep else name


def variant_name(variant: str) -> str:
    return paper.PAPER_VARIANT_NAMES.get(variant, variant)


def metric_text(g: Group | None, name: str, percent: bool, notes: Footnotes) -> str:
    m = g.metric(name) if g else None
    return notes.ours(fmt(m.value if m else None, percent), g)


# --------------------------------------------------------------------------- Table I


def table1_md(col: Collected, notes: Footnotes) -> list[str]:
    t1 = col.table("accuracy", "table1")
    datasets = ordered(paper.DATASETS, [*paper.DATASETS, *(k[0] for k in t1)])
    models = ordered(paper.MODELS, [k[1] for k in t1] + list(paper.MODELS))
    hops = sorted(set(paper.HOPS) | {k[2] for k in t1 if k[2] is not None})
    lines = [
        "## Table I — test accuracy on the expert data sets",
        "",
        "Best test accuracy over seeds (the paper: best of 5 runs); paper in parentheses.",
        "",
    ]
    header = ["Model"] + [f"{ds} {h}hop" for ds in datasets for h in hops]
    rows = []
    for m in models:
        row = [model_name(m)]
        for ds in datasets:
            for h in hops:
                g = t1.get((ds, m, h))
                st = g.accuracy() if g else None
                row.append(
                    pair(notes.ours(fmt(st.best if st else None), g), paper.table1(ds, m, h))
                )
        rows.append(row)
    lines += md_table(header, rows)
    detail = []
    for (ds, m, h), g in sorted(
        t1.items(), key=lambda kv: paper_order(kv[0], (datasets, models, hops))
    ):
        st = g.accuracy()
        if st is None:
            continue
        detail.append(
            [
                ds,
                model_name(m),
                str(h),
                f"{st.best:.3f}",
                str(st.best_seed) if st.best_seed is not None else "?",
                f"{st.mean:.3f} ± {st.std:.3f}",
                f"[{st.low:.3f}–{st.high:.3f}]",
                str(st.n),
                fmt(g.mean("val_accuracy")),
                fmt(paper.table1(ds, m, h)),
            ]
        )
    if detail:
        lines += [
            "",
            "Table I over seeds (mean ± std and min–max over ok seeds; val = mean validation "
            "accuracy):",
            "",
        ]
        lines += md_table(
            [
                "data set",
                "model",
                "hops",
                "best",
                "best seed",
                "mean ± std",
                "min–max",
                "seeds",
                "val",
                "paper",
            ],
            detail,
        )
    return [*lines, ""]


# --------------------------------------------------------------------------- Table II

TABLE2_DETAIL_METRICS: tuple[tuple[str, bool], ...] = (
    ("success_rate", False),
    ("flowtime_increase_success", True),
    ("flowtime_increase_all", True),
    ("all_success_rate", False),
    ("collisions_per_robot", False),
    ("makespan", False),
    ("decision_latency_ms_step", False),
    ("decision_latency_ms_robot", False),
)
"""Closed-loop metrics of the Table II detail table (name, shown in percent)."""


def table2_md(col: Collected, notes: Footnotes) -> list[str]:
    t2 = col.table("rollout", "table2")
    maps = ordered(paper.MAP_TYPES, [*paper.MAP_TYPES, *(k[0] for k in t2)])
    models = ordered(paper.MODELS, [k[1] for k in t2 if k[1] != EXPERT] + list(paper.MODELS))
    hops = sorted(set(paper.HOPS) | {k[2] for k in t2 if k[2] is not None})
    lines = [
        "## Table II — flowtime increase and success rate on random maps",
        "",
        "FT in % (ours: `flowtime_increase_success`, mean over robots that reached their goal), "
        "SR as a fraction; paper in parentheses. The expert row is the reference (hop-"
        "independent; the paper has none).",
        "",
    ]
    header = ["Model"]
    for mt in maps:
        header += [f"{mt} FT% {h}hop" for h in hops] + [f"{mt} SR {h}hop" for h in hops]
    expert_row = ["Expert (reference)"]
    for mt in maps:
        g = t2.get((mt, EXPERT, None))
        ft = metric_text(g, "flowtime_increase_success", True, notes)
        sr = metric_text(g, "success_rate", False, notes)
        expert_row += [ft] * len(hops) + [sr] * len(hops)
    rows = [expert_row]
    for m in models:
        row = [model_name(m)]
        for mt in maps:
            fts, srs = [], []
            for h in hops:
                g = t2.get((mt, m, h))
                p = paper.table2(mt, m, h) or {}
                ft = metric_text(g, "flowtime_increase_success", True, notes)
                fts.append(pair(ft, p.get("flowtime_increase"), True))
                srs.append(
                    pair(metric_text(g, "success_rate", False, notes), p.get("success_rate"))
                )
            row += fts + srs
        rows.append(row)
    lines += md_table(header, rows)

    def order(kv: tuple[tuple[str, str, Any], Group]) -> tuple:
        (mt, m, h), _ = kv
        return (mt, m != EXPERT, _sort_key((m, -1 if h is None else h)))

    detail = []
    for (mt, m, h), g in sorted(t2.items(), key=order):
        if not g.ok:
            continue
        row = [mt, "Expert" if m == EXPERT else model_name(m), DASH if h is None else str(h)]
        for name, pct in TABLE2_DETAIL_METRICS:
            v = g.metric(name)
            d = 1 if name == "makespan" else 3
            if v is None:
                row.append(DASH)
            elif v.low is None or v.high is None:
                row.append(fmt(v.value, pct, d))
            else:
                row.append(f"{fmt(v.value, pct, d)} [{fmt(v.low, pct, d)}, {fmt(v.high, pct, d)}]")
        row.append(", ".join(str(r.maps) for r in g.ok if r.maps is not None) or DASH)
        row.append(str(len(g.ok)))
        detail.append(row)
    if detail:
        lines += [
            "",
            "Table II details (value [95 % bootstrap CI over maps]; FT in %; latency in ms):",
            "",
        ]
        lines += md_table(
            ["map", "model", "hops", "SR", "FT (reached)", "FT (all)", "all-reach rate"]
            + ["collisions/robot", "makespan", "ms/step", "ms/robot", "maps", "runs"],
            detail,
        )
    return [*lines, ""]


# --------------------------------------------------------------------------- Table III


def table3_acc(
    col: Collected, ds: str, variant: str, h: int | None
) -> tuple[Group | None, SeedStats | None, bool]:
    """(group, stats, fallback?) of Table III accuracy, falling back on Table I's GeoGNN."""
    g = col.table("accuracy", "table3").get((ds, variant, h))
    st = g.accuracy() if g else None
    if st is None and variant == "bbf-sbf":
        g1 = col.table("accuracy", "table1").get((ds, "geognn", h))
        st1 = g1.accuracy() if g1 else None
        if st1 is not None:
            return g1, st1, True
    return g, st, False


def table3_roll(col: Collected, mt: str, variant: str, h: int | None) -> tuple[Group | None, bool]:
    """(group, fallback?) of Table III FT/SR, falling back on Table II's GeoGNN."""
    g = col.table("rollout", "table3").get((mt, variant, h))
    if (g is None or not g.ok) and variant == "bbf-sbf":
        g2 = col.table("rollout", "table2").get((mt, "geognn", h))
        if g2 is not None and g2.ok:
            return g2, True
    return g, False


def table3_hops(col: Collected) -> list[int | None]:
    """The hops of Table III's cells (the paper's hop when there are none)."""
    hs = {k[2] for k in col.table("accuracy", "table3")}
    hs |= {k[2] for k in col.table("rollout", "table3")}
    return sorted(hs, key=lambda x: -1 if x is None else x) or [paper.TABLE3_HOPS]


def table3_variants(col: Collected) -> list[str]:
    seen = [k[1] for k in col.table("accuracy", "table3")]
    seen += [k[1] for k in col.table("rollout", "table3")]
    return ordered((*paper.VARIANTS, "fourier"), seen + list(paper.VARIANTS))


def table3_md(col: Collected, notes: Footnotes) -> list[str]:
    t3 = col.table("accuracy", "table3")
    variants = table3_variants(col)
    hops_list = table3_hops(col)
    maps = list(paper.MAP_TYPES)
    extra_ds = ordered([], [k[0] for k in t3 if k[0] not in paper.TABLE3_DATASET_OF_MAP.values()])
    hop_txt = ", ".join(DASH if h is None else str(h) for h in hops_list)
    lines = [
        "## Table III — ablation of the interaction layer's edge basis",
        "",
        f"GeoGNN; ours at hop = {hop_txt}, the paper at hop = {paper.TABLE3_HOPS} "
        "(paper numbers are shown only on hop-2 rows). Acc: best test accuracy over seeds; "
        f"Simple/Complex map Acc = the `{paper.TABLE3_DATASET_OF_MAP['simple']}` / "
        f"`{paper.TABLE3_DATASET_OF_MAP['complex']}` data sets; FT in %. `{FALLBACK_MARK}`: "
        "taken from the Table I / II run of the same configuration.",
        "",
    ]
    header = ["GeoGNN"]
    for mt in maps:
        header += [f"{mt} Acc", f"{mt} FT%", f"{mt} SR"]
    header += [f"{ds} Acc" for ds in extra_ds]

    def acc_cell(ds: str, v: str, h: int | None) -> str:
        g, st, fb = table3_acc(col, ds, v, h)
        text = fmt(st.best if st else None)
        return notes.ours(text + FALLBACK_MARK if fb else text, g)

    rows = []
    for h in hops_list:
        for v in variants:
            label = variant_name(v)
            if len(hops_list) > 1 or h != paper.TABLE3_HOPS:
                label += f" (hop {DASH if h is None else h})"
            row = [label]
            for mt in maps:
                ds = paper.TABLE3_DATASET_OF_MAP[mt]
                row.append(pair(acc_cell(ds, v, h), paper.table3(ds, v, h)))
                g, fb = table3_roll(col, mt, v, h)
                pr = paper.table3_rollout(mt, v, h) or {}
                ft = metric_text(g, "flowtime_increase_success", True, notes)
                sr = metric_text(g, "success_rate", False, notes)
                if fb:
                    ft, sr = (x if x == DASH else x + FALLBACK_MARK for x in (ft, sr))
                row.append(pair(ft, pr.get("flowtime_increase"), True))
                row.append(pair(sr, pr.get("success_rate")))
            row += [acc_cell(ds, v, h) for ds in extra_ds]
            rows.append(row)
    lines += md_table(header, rows)
    detail = []
    datasets3 = ordered([], (k[0] for k in t3))
    for (ds, v, h), g in sorted(
        t3.items(), key=lambda kv: paper_order(kv[0], (datasets3, variants, hops_list))
    ):
        st = g.accuracy()
        if st is None:
            continue
        detail.append(
            [
                ds,
                variant_name(v),
                DASH if h is None else str(h),
                f"{st.best:.3f}",
                f"{st.mean:.3f} ± {st.std:.3f}",
                f"[{st.low:.3f}–{st.high:.3f}]",
                str(st.n),
                fmt(paper.table3(ds, v, h)),
            ]
        )
    if detail:
        lines += ["", "Table III over seeds:", ""]
        lines += md_table(
            ["data set", "variant", "hops", "best", "mean ± std", "min–max", "seeds", "paper"],
            detail,
        )
    return [*lines, ""]
