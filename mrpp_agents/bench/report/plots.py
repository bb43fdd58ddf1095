"""PNG plots of the report (matplotlib, imported lazily).

``table1_accuracy.png``
    Grouped bars of test accuracy per model × hops, one panel per data set. The bar is
    the best seed (the paper's protocol); when several seeds exist a black whisker spans
    the **min–max over seeds** around the seed mean (a bootstrap over 1–5 seeds says
    little more). The paper's value is a red diamond.
``table2_sr_ft.png``
    Success rate and flowtime increase (over the robots that reached their goal, in %)
    per model × hops, one column of panels per map type, with the cell summary's 95 %
    bootstrap CI over maps as whiskers; the expert is a dashed line; paper values are
    red diamonds.
``table3_ablation.png``
    Test accuracy (and SR/FT where the results hold closed-loop numbers) per Table III
    variant, same conventions as the Table I plot.

A plot without data is not written (and :func:`write_plots` removes a stale one).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mrpp_agents.bench import paper_numbers as paper
from mrpp_agents.bench.records import EXPERT
from mrpp_agents.bench.report.collect import Collected, MetricStats, SeedStats, ordered
from mrpp_agents.bench.report.tables import (
    FALLBACK_MARK,
    table3_acc,
    table3_hops,
    table3_roll,
    table3_variants,
)


@dataclass(frozen=True)
class _Bar:
    """One bar: height ``value``; whisker ``low``–``high`` around ``point``; paper marker."""

    value: float
    low: float | None = None
    high: float | None = None
    point: float | None = None
    paper: float | None = None


def _grouped(ax, groups: list[str], series: list, bars: dict, series_label) -> None:
    """Grouped bars: x = ``groups``, one bar per ``series`` item, ``bars[(group, s)]``."""
    width = 0.8 / max(1, len(series))
    legend: set[str] = set()
    # Colour by hop count (1 blue, 2 green, 3 purple) so that all plots agree.
    cmap = ["#CCB974", "#4C72B0", "#55A868", "#8172B2", "#64B5CD", "#C44E52"]
    for j, s in enumerate(series):
        xs, hs, pts, pxs, pys = [], [], [], [], []
        for i, grp in enumerate(groups):
            b = bars.get((grp, s))
            if b is None:
                continue
            x = i - 0.4 + width * (j + 0.5)
            xs.append(x)
            hs.append(b.value)
            if b.low is not None and b.high is not None:
                p = b.value if b.point is None else b.point
                pts.append((x, p, max(0.0, p - b.low), max(0.0, b.high - p)))
            if b.paper is not None:
                pxs.append(x)
                pys.append(b.paper)
        if not xs:
            continue
        label = series_label(s)
        ax.bar(
            xs,
            hs,
            width * 0.9,
            color=cmap[(s if isinstance(s, int) else j) % len(cmap)],
            label=label,
        )
        if pts:
            arr = np.array(pts)
            ax.errorbar(
                arr[:, 0], arr[:, 1], yerr=arr[:, 2:].T, fmt="none", ecolor="black", capsize=3
            )
        if pxs:
            lab = None if "paper" in legend else "paper"
            legend.add("paper")
            ax.scatter(pxs, pys, marker="D", color="#D62728", s=22, zorder=5, label=lab)
    ax.set_xticks(range(len(groups)))
    ax.set_xticklabels(groups, rotation=30, ha="right", fontsize=8)
    ax.grid(axis="y", alpha=0.3)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def _new_figure(n_panels: int, rows: int = 1, panel_w: float = 4.2, panel_h: float = 3.4):
    from matplotlib.figure import Figure  # lazy: matplotlib only when a plot is drawn

    cols = max(1, n_panels)
    fig = Figure(figsize=(max(6.0, panel_w * cols), panel_h * rows + 0.4))
    axes = fig.subplots(rows, cols, squeeze=False)
    return fig, axes


def _acc_bar(st: SeedStats, paper_value: float | None) -> _Bar:
    if st.n > 1:
        return _Bar(st.best, st.low, st.high, st.mean, paper_value)
    return _Bar(st.best, paper=paper_value)


def _metric_bar(m: MetricStats, scale: float, paper_value: float | None) -> _Bar:
    """A closed-loop metric's bar (value, CI whisker, paper marker) times ``scale``."""
    return _Bar(
        m.value * scale,
        None if m.low is None else m.low * scale,
        None if m.high is None else m.high * scale,
        None,
        None if paper_value is None else paper_value * scale,
    )


def _plot_table1(col: Collected, path: Path) -> Path | None:
    data: dict[str, dict] = {}
    for (ds, m, h), g in col.table("accuracy", "table1").items():
        st = g.accuracy()
        if st is not None:
            data.setdefault(ds, {})[(m, h)] = _acc_bar(st, paper.table1(ds, m, h))
    datasets = ordered(paper.DATASETS, data)
    if not datasets:
        return None
    fig, axes = _new_figure(len(datasets))
    for ax, ds in zip(axes[0], datasets):
        bars = data[ds]
        models = ordered(paper.MODELS, (k[0] for k in bars))
        hops = sorted({k[1] for k in bars}, key=lambda x: -1 if x is None else x)
        labelled = {(paper.PAPER_MODEL_NAMES.get(m, m), h): b for (m, h), b in bars.items()}
        _grouped(
            ax,
            [paper.PAPER_MODEL_NAMES.get(m, m) for m in models],
            hops,
            labelled,
            lambda h: f"{h} hop" if h is not None else "hops ?",
        )
        ax.set_title(ds, fontsize=10)
        ax.set_ylim(0.0, 1.05)
        ax.set_ylabel("test accuracy (best seed)")
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle("Table I — bar: best seed; whisker: min–max over seeds; ◆: paper", fontsize=9)
    return _save(fig, path)


def _plot_table2(col: Collected, path: Path) -> Path | None:
    specs = [
        ("success_rate", "success rate", False, "success_rate"),
        ("flowtime_increase_success", "flowtime increase (reached) %", True, "flowtime_increase"),
    ]
    data: dict[tuple[str, str], dict] = {}
    expert: dict[tuple[str, str], float] = {}
    for (mt, m, h), g in col.table("rollout", "table2").items():
        for name, _, pct, pkey in specs:
            v = g.metric(name)
            if v is None:
                continue
            scale = 100.0 if pct else 1.0
            if m == EXPERT:
                expert[(mt, name)] = v.value * scale
                continue
            p = (paper.table2(mt, m, h) or {}).get(pkey)
            label = (paper.PAPER_MODEL_NAMES.get(m, m), h)
            data.setdefault((mt, name), {})[label] = _metric_bar(v, scale, p)
    maps = ordered(paper.MAP_TYPES, {k[0] for k in list(data) + list(expert)})
    if not maps:
        return None
    fig, axes = _new_figure(len(maps), rows=2)
    for j, mt in enumerate(maps):
        for i, (name, ylabel, _, _) in enumerate(specs):
            ax = axes[i][j]
            bars = data.get((mt, name), {})
            models = ordered(
                [paper.PAPER_MODEL_NAMES[m] for m in paper.MODELS], (k[0] for k in bars)
            )
            hops = sorted({k[1] for k in bars}, key=lambda x: -1 if x is None else x)
            _grouped(ax, models, hops, bars, lambda h: f"{h} hop")
            if (mt, name) in expert:
                ax.axhline(expert[(mt, name)], ls="--", color="gray", label="expert")
            ax.set_title(f"{mt} map — {ylabel}", fontsize=10)
            ax.set_ylabel(ylabel)
            if name == "success_rate":
                ax.set_ylim(0.0, 1.05)
            if bars or (mt, name) in expert:
                ax.legend(fontsize=7)
    fig.suptitle("Table II — whisker: 95 % bootstrap CI over maps; ◆: paper", fontsize=9)
    return _save(fig, path)


def _variant_label(variant: str, fallback: bool) -> str:
    return paper.PAPER_VARIANT_NAMES.get(variant, variant) + (FALLBACK_MARK if fallback else "")


def _plot_table3(col: Collected, path: Path) -> Path | None:
    panels: list[tuple[str, str, dict]] = []
    hops_list = table3_hops(col)
    datasets = ordered(
        [paper.TABLE3_DATASET_OF_MAP[m] for m in paper.MAP_TYPES],
        (k[0] for k in col.table("accuracy", "table3")),
    )
    variants = table3_variants(col)
    for ds in datasets:
        bars = {}
        for v in variants:
            for h in hops_list:
                g, st, fb = table3_acc(col, ds, v, h)
                if st is not None:
                    bars[(_variant_label(v, fb), h)] = _acc_bar(st, paper.table3(ds, v, h))
        if bars:
            panels.append((f"{ds} — accuracy", "test accuracy (best seed)", bars))
    rollout3 = col.table("rollout", "table3")
    if rollout3:
        for mt in ordered(paper.MAP_TYPES, (k[0] for k in rollout3)):
            for name, pkey, label, scale in (
                ("success_rate", "success_rate", "success rate", 1.0),
                ("flowtime_increase_success", "flowtime_increase", "FT (reached) %", 100.0),
            ):
                bars = {}
                for v in variants:
                    for h in hops_list:
                        g, fb = table3_roll(col, mt, v, h)
                        m = g.metric(name) if g else None
                        if m is None:
                            continue
                        p = (paper.table3_rollout(mt, v, h) or {}).get(pkey)
                        bars[(_variant_label(v, fb), h)] = _metric_bar(m, scale, p)
                if bars:
                    panels.append((f"{mt} map — {label}", label, bars))
    if not panels:
        return None
    fig, axes = _new_figure(len(panels))
    for ax, (title, ylabel, bars) in zip(axes[0], panels):
        groups = list(dict.fromkeys(k[0] for k in bars))  # insertion order = variants
        hops = sorted({k[1] for k in bars}, key=lambda x: -1 if x is None else x)
        _grouped(ax, groups, hops, bars, lambda h: f"{h} hop")
        ax.set_title(title, fontsize=10)
        ax.set_ylabel(ylabel)
        if "accuracy" in ylabel or "success" in ylabel:
            ax.set_ylim(0.0, 1.05)
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle(
        "Table III — whisker: min–max over seeds (acc) or 95 % CI (SR, FT)\n"
        f"◆: paper (hop {paper.TABLE3_HOPS}); ‡: from the Table I/II run",
        fontsize=9,
    )
    return _save(fig, path)


PLOTS: tuple[tuple[str, Callable[[Collected, Path], Path | None]], ...] = (
    ("table1_accuracy.png", _plot_table1),
    ("table2_sr_ft.png", _plot_table2),
    ("table3_ablation.png", _plot_table3),
)
"""File name → renderer of each plot (a renderer returns ``None`` without data)."""


def write_plots(col: Collected, out: Path) -> list[Path]:
    """Write every plot with data into ``out``; remove a plot file that has no data now
    (so no stale plot stays beside a rewritten ``tables.md``). A plot that fails to
    render is skipped with a warning (and its old file removed)."""
    written = []
    for name, render in PLOTS:
        path = out / name
        try:
            result = render(col, path)
        except Exception as error:  # a plot must never sink the report
            warnings.warn(f"{name} not written: {error!r}", stacklevel=2)
            result = None
        if result is None:
            path.unlink(missing_ok=True)
        else:
            written.append(result)
    return written
