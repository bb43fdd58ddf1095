"""Turn the harness's ``results.json`` into ``tables.md`` and PNG plots.

:func:`write_report` writes, into ``out_dir``:

``tables.md``
    A header (preset, seeds, hardware, versions from ``results["environment"]``), then
    Tables I–III laid out like the paper's, every cell ``ours (paper)``, a per-cell
    detail table for each, a "Speed" section (``name: figure = value``) and the list of
    failed cells (``[F1]``, ``[F2]``, … footnotes with their error).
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

Conventions:

* **Table I / III protocol.** The paper reports the best of 5 runs, so a cell with
  several seeds shows the **maximum test accuracy over its ok seeds**; the detail table
  gives mean ± standard deviation and [min–max] over seeds. Failed seeds of a cell that
  still has ok seeds add a footnote mark to the value.
* **Missing cells** (not run by this preset) print ``—``; a cell whose every seed failed
  prints ``failed [Fn]``. Neither is plotted. A partial or malformed results file never
  raises: unknown or broken cells are skipped.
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

Run as ``python -m mrpp_agents.bench.report results.json [out_dir]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mrpp_agents.bench import paper_numbers as paper

DASH = "—"
"""Printed for a cell that was not run (or a paper cell that the paper leaves empty)."""

FALLBACK_MARK = "‡"
"""Marks a Table III value taken from the Table I/II run of the same configuration."""

_EXPERT = "expert"


# --------------------------------------------------------------------------- helpers


def _num(x: Any) -> float | None:
    """``x`` as a finite float, else ``None``."""
    if isinstance(x, bool):
        return None
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _int_or_none(x: Any) -> int | None:
    v = _num(x)
    return None if v is None else int(v)


def _ordered(preferred: Sequence, seen: Iterable) -> list:
    """``preferred`` items that were seen, in order, then the other seen ones."""
    seen = list(dict.fromkeys(s for s in seen if s is not None))
    return [p for p in preferred if p in seen] + [s for s in seen if s not in preferred]


def _fmt(v: float | None, percent: bool = False, digits: int = 3) -> str:
    if v is None:
        return DASH
    return f"{100.0 * v:.1f}" if percent else f"{v:.{digits}f}"


def _one_line(error: Any, limit: int = 300) -> str:
    """A traceback's last non-empty line (the exception), markdown-safe and short."""
    text = str(error) if error not in (None, "") else "no error message"
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    line = lines[-1] if lines else text
    line = line.replace("|", "\\|")
    return line if len(line) <= limit else line[: limit - 1] + "…"


def _cells(results: Any) -> list[dict]:
    if not isinstance(results, dict):
        return []
    cells = results.get("cells")
    if not isinstance(cells, list):
        return []
    return [c for c in cells if isinstance(c, dict)]


def _ok(cell: dict) -> bool:
    return cell.get("status") == "ok"


def _failed(cell: dict) -> bool:
    return cell.get("status") not in ("ok", None) or (
        cell.get("status") is None and cell.get("error")
    )


def _hops_key(model: Any, hops: Any) -> int | None:
    """Column of a cell: CNN (no interaction layer, so its ``hops`` is ignored and the
    harness trains it once) always sits in the 1-hop column, as in the paper."""
    if model == "cnn":
        return 1
    return _int_or_none(hops)


class _Footnotes:
    """Numbers failed cells ``[F1]``, ``[F2]``, … in order of first mention."""

    def __init__(self) -> None:
        self.items: dict[str, tuple[str, str]] = {}

    def mark(self, cell: dict) -> str:
        key = str(cell.get("key") or f"<cell without key #{len(self.items) + 1}>")
        if key not in self.items:
            self.items[key] = (f"F{len(self.items) + 1}", _one_line(cell.get("error")))
        return f"[{self.items[key][0]}]"

    def marks(self, cells: Iterable[dict]) -> str:
        return " ".join(self.mark(c) for c in cells)


# --------------------------------------------------------------------------- seeds


@dataclass(frozen=True)
class SeedStats:
    """Accuracy of one cell over its seeds (Table I/III protocol).

    Attributes:
        best: max over ok seeds — the value the paper's protocol reports.
        mean, std, low, high: mean, population standard deviation, min and max over ok
            seeds.
        n: number of ok seeds with a value.
        best_seed: the seed that gave ``best`` (``None`` if unknown).
    """

    best: float
    mean: float
    std: float
    low: float
    high: float
    n: int
    best_seed: int | None = None


def seed_stats(values: Sequence[float], seeds: Sequence[Any] | None = None) -> SeedStats | None:
    """Best-of-seeds statistics of ``values`` (non-finite values ignored); ``None`` if empty."""
    pairs = [(v, s) for v, s in zip(values, seeds or [None] * len(values)) if _num(v) is not None]
    if not pairs:
        return None
    vals = [float(v) for v, _ in pairs]
    mean = sum(vals) / len(vals)
    std = math.sqrt(sum((v - mean) ** 2 for v in vals) / len(vals))
    i = max(range(len(vals)), key=vals.__getitem__)
    return SeedStats(
        best=vals[i],
        mean=mean,
        std=std,
        low=min(vals),
        high=max(vals),
        n=len(vals),
        best_seed=_int_or_none(pairs[i][1]),
    )


@dataclass
class _Group:
    """All cells of one table entry (over seeds)."""

    ok: list[dict] = field(default_factory=list)
    failed: list[dict] = field(default_factory=list)

    def add(self, cell: dict) -> None:
        if _ok(cell):
            self.ok.append(cell)
        elif _failed(cell):
            self.failed.append(cell)

    def accuracy(self, key: str = "test_accuracy") -> SeedStats | None:
        return seed_stats([c.get(key) for c in self.ok], [c.get("seed") for c in self.ok])

    def metric(self, name: str) -> tuple[float, float | None, float | None, int] | None:
        """Mean value over ok cells of ``summary[name]`` and the envelope of their CIs."""
        vals, lows, highs = [], [], []
        for c in self.ok:
            summary = c.get("summary")
            m = summary.get(name) if isinstance(summary, dict) else None
            if isinstance(m, dict):
                v = _num(m.get("value"))
                if v is not None:
                    vals.append(v)
                    lows.append(_num(m.get("ci_low")))
                    highs.append(_num(m.get("ci_high")))
            elif _num(m) is not None:
                vals.append(_num(m))
                lows.append(None)
                highs.append(None)
        if not vals:
            return None
        lo = min((x for x in lows if x is not None), default=None)
        hi = max((x for x in highs if x is not None), default=None)
        return sum(vals) / len(vals), lo, hi, len(vals)


def _ours_text(text: str, group: _Group | None, notes: _Footnotes) -> str:
    """``text`` (a value) with failure marks, ``failed [Fn]``, or ``—``."""
    if group is None:
        return DASH
    if text == DASH:
        if group.failed:
            return f"failed {notes.marks(group.failed)}"
        return DASH
    if group.failed:
        return f"{text} {notes.marks(group.failed)}"
    return text


def _pair(ours: str, theirs: float | None, percent: bool = False) -> str:
    return f"{ours} ({_fmt(theirs, percent)})"


def _md_table(header: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * len(header)) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out


# --------------------------------------------------------------------------- grouping


@dataclass
class _Collected:
    table1: dict[tuple[str, str, int | None], _Group]
    table2: dict[tuple[str, str, int | None], _Group]
    table3: dict[tuple[str, str, int | None], _Group]
    table3_rollout: dict[tuple[str, str, int | None], _Group]
    speed: list[dict]
    other: list[dict]


def _variant(cell: dict) -> str:
    v = cell.get("variant")
    if isinstance(v, str) and v:
        return v
    model = str(cell.get("model") or "")
    return model.split("-", 1)[1] if model.startswith("geognn-") else "bbf-sbf"


def _collect(results: Any) -> _Collected:
    col = _Collected({}, {}, {}, {}, [], [])
    for c in _cells(results):
        table = c.get("table")
        try:
            if table == "table1":
                if c.get("dataset") is None or c.get("model") is None:
                    raise KeyError
                key = (str(c["dataset"]), str(c["model"]), _hops_key(c["model"], c.get("hops")))
                col.table1.setdefault(key, _Group()).add(c)
            elif table == "table2":
                if c.get("map_type") is None or c.get("model") is None:
                    raise KeyError
                model = str(c["model"])
                hops = None if model == _EXPERT else _hops_key(model, c.get("hops"))
                col.table2.setdefault((str(c["map_type"]), model, hops), _Group()).add(c)
            elif table == "table3":
                hops = _int_or_none(c.get("hops"))
                if c.get("dataset") is not None and (
                    not _ok(c) or _num(c.get("test_accuracy")) is not None
                ):
                    key = (str(c["dataset"]), _variant(c), hops)
                    col.table3.setdefault(key, _Group()).add(c)
                if c.get("map_type") is not None and isinstance(c.get("summary"), dict):
                    key = (str(c["map_type"]), _variant(c), hops)
                    col.table3_rollout.setdefault(key, _Group()).add(c)
            elif table == "speed":
                col.speed.append(c)
            else:
                col.other.append(c)
        except (KeyError, TypeError):
            col.other.append(c)
    return col


# --------------------------------------------------------------------------- markdown


def _header(results: dict, col: _Collected) -> list[str]:
    env = results.get("environment") if isinstance(results.get("environment"), dict) else {}
    preset = results.get("preset", "?")
    seeds = results.get("seeds")
    seeds_txt = ", ".join(str(s) for s in seeds) if isinstance(seeds, list) and seeds else "?"
    hw = [f"device `{env.get('device', '?')}`"]
    for k, label in (("cpu", "CPU"), ("cpus", "CPU count"), ("platform", "platform")):
        if env.get(k):
            hw.append(f"{label} `{env[k]}`")
    version_keys = ["python", "torch", "numpy", "mrpp_geognn"]
    versions = [f"{k} {env[k]}" for k in version_keys if env.get(k)]
    rest = [
        f"{k}={v}"
        for k, v in env.items()
        if k not in version_keys and k not in ("cpu", "cpus", "platform", "device")
    ]
    cells = _cells(results)
    n_ok = sum(_ok(c) for c in cells)
    n_failed = sum(bool(_failed(c)) for c in cells)
    lines = [
        f"# MRPP-GeoGNN benchmark — preset `{preset}`",
        "",
        f"- Seeds: {seeds_txt}",
        f"- Hardware: {'; '.join(hw)}",
        f"- Versions: {', '.join(versions) if versions else '?'}",
    ]
    if rest:
        lines.append(f"- Environment: {', '.join(rest)}")
    lines += [
        f"- Cells: {len(cells)} ({n_ok} ok, {n_failed} failed, "
        f"{len(cells) - n_ok - n_failed} other)",
        "",
        f"Every cell reads `ours (paper)`. `{DASH}`: not run by this preset (or not in the "
        "paper); `failed [Fn]`: every seed failed, see *Failed cells* at the end. The paper's "
        "numbers are from its ROS setting (15 robots, 500 maps); ours from this package's "
        "simulator and this preset's budget.",
        "",
    ]
    return lines


def _table1_md(col: _Collected, notes: _Footnotes) -> list[str]:
    t1 = col.table1
    datasets = _ordered(paper.DATASETS, [*paper.DATASETS, *(k[0] for k in t1)])
    models = _ordered(paper.MODELS, [k[1] for k in t1] + list(paper.MODELS))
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
        row = [paper.PAPER_MODEL_NAMES.get(m, m)]
        for ds in datasets:
            for h in hops:
                g = t1.get((ds, m, h))
                st = g.accuracy() if g else None
                ours = _ours_text(_fmt(st.best if st else None), g, notes)
                row.append(_pair(ours, paper.table1(ds, m, h)))
        rows.append(row)
    lines += _md_table(header, rows)
    detail = []
    for (ds, m, h), g in sorted(
        t1.items(), key=lambda kv: _paper_order(kv[0], (datasets, models, hops))
    ):
        st = g.accuracy()
        if st is None:
            continue
        detail.append(
            [
                ds,
                paper.PAPER_MODEL_NAMES.get(m, m),
                str(h),
                f"{st.best:.3f}",
                str(st.best_seed) if st.best_seed is not None else "?",
                f"{st.mean:.3f} ± {st.std:.3f}",
                f"[{st.low:.3f}–{st.high:.3f}]",
                str(st.n),
                _fmt(_mean(c.get("val_accuracy") for c in g.ok)),
                _fmt(paper.table1(ds, m, h)),
            ]
        )
    if detail:
        lines += [
            "",
            "Table I over seeds (mean ± std and min–max over ok seeds; val = mean validation "
            "accuracy):",
            "",
        ]
        lines += _md_table(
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


def _paper_order(key: tuple, orders: tuple[Sequence, ...]) -> tuple:
    """Sort key: each field's position in its display order (unknown ones last)."""
    return tuple((o.index(x), "") if x in o else (len(o), str(x)) for x, o in zip(key, orders))


def _sort_key(key: tuple) -> tuple:
    return tuple((0, x) if isinstance(x, int) else (1, str(x)) for x in key)


def _mean(values: Iterable[Any]) -> float | None:
    vals = [v for v in (_num(x) for x in values) if v is not None]
    return sum(vals) / len(vals) if vals else None


def _metric_text(g: _Group | None, name: str, percent: bool, notes: _Footnotes) -> str:
    m = g.metric(name) if g else None
    return _ours_text(_fmt(m[0] if m else None, percent), g, notes)


def _table2_md(col: _Collected, notes: _Footnotes) -> list[str]:
    t2 = col.table2
    maps = _ordered(paper.MAP_TYPES, [*paper.MAP_TYPES, *(k[0] for k in t2)])
    models = _ordered(paper.MODELS, [k[1] for k in t2 if k[1] != _EXPERT] + list(paper.MODELS))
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
    rows = []
    expert_row = ["Expert (reference)"]
    for mt in maps:
        g = t2.get((mt, _EXPERT, None))
        ft = _metric_text(g, "flowtime_increase_success", True, notes)
        sr = _metric_text(g, "success_rate", False, notes)
        expert_row += [ft] * len(hops) + [sr] * len(hops)
    rows.append(expert_row)
    for m in models:
        row = [paper.PAPER_MODEL_NAMES.get(m, m)]
        for mt in maps:
            fts, srs = [], []
            for h in hops:
                g = t2.get((mt, m, h))
                p = paper.table2(mt, m, h) or {}
                fts.append(
                    _pair(
                        _metric_text(g, "flowtime_increase_success", True, notes),
                        p.get("flowtime_increase"),
                        True,
                    )
                )
                srs.append(
                    _pair(_metric_text(g, "success_rate", False, notes), p.get("success_rate"))
                )
            row += fts + srs
        rows.append(row)
    lines += _md_table(header, rows)

    detail = []
    metrics = [
        ("success_rate", False),
        ("flowtime_increase_success", True),
        ("flowtime_increase_all", True),
        ("all_success_rate", False),
        ("collisions_per_robot", False),
        ("makespan", False),
        ("decision_latency_ms_step", False),
        ("decision_latency_ms_robot", False),
    ]

    def order(kv):
        (mt, m, h), _ = kv
        return (mt, m != _EXPERT, _sort_key((m, -1 if h is None else h)))

    for (mt, m, h), g in sorted(t2.items(), key=order):
        if not g.ok:
            continue
        row = [mt, "Expert" if m == _EXPERT else paper.PAPER_MODEL_NAMES.get(m, m)]
        row.append(DASH if h is None else str(h))
        for name, pct in metrics:
            v = g.metric(name)
            d = 1 if name == "makespan" else 3
            if v is None:
                row.append(DASH)
            elif v[1] is None or v[2] is None:
                row.append(_fmt(v[0], pct, d))
            else:
                lo, hi = _fmt(v[1], pct, d), _fmt(v[2], pct, d)
                row.append(f"{_fmt(v[0], pct, d)} [{lo}, {hi}]")
        maps_n = [_int_or_none(c.get("maps")) for c in g.ok]
        row.append(", ".join(str(x) for x in maps_n if x is not None) or DASH)
        row.append(str(len(g.ok)))
        detail.append(row)
    if detail:
        lines += [
            "",
            "Table II details (value [95 % bootstrap CI over maps]; FT in %; latency in ms):",
            "",
        ]
        lines += _md_table(
            ["map", "model", "hops", "SR", "FT (reached)", "FT (all)", "all-reach rate"]
            + ["collisions/robot", "makespan", "ms/step", "ms/robot", "maps", "runs"],
            detail,
        )
    return [*lines, ""]


def _table3_acc(col: _Collected, ds: str, variant: str, h: int | None):
    """(group, stats, fallback?) of Table III accuracy, falling back on Table I's GeoGNN."""
    g = col.table3.get((ds, variant, h))
    st = g.accuracy() if g else None
    if st is None and variant == "bbf-sbf":
        g1 = col.table1.get((ds, "geognn", h))
        st1 = g1.accuracy() if g1 else None
        if st1 is not None:
            return g1, st1, True
    return g, st, False


def _table3_roll(col: _Collected, mt: str, variant: str, h: int | None):
    """(group, fallback?) of Table III FT/SR, falling back on Table II's GeoGNN."""
    g = col.table3_rollout.get((mt, variant, h))
    if (g is None or not g.ok) and variant == "bbf-sbf":
        g2 = col.table2.get((mt, "geognn", h))
        if g2 is not None and g2.ok:
            return g2, True
    return g, False


def _table3_hops(col: _Collected) -> list[int | None]:
    hs = {k[2] for k in col.table3} | {k[2] for k in col.table3_rollout}
    return sorted(hs, key=lambda x: -1 if x is None else x) or [paper.TABLE3_HOPS]


def _table3_md(col: _Collected, notes: _Footnotes) -> list[str]:
    variants = _ordered(
        (*paper.VARIANTS, "fourier"),
        [k[1] for k in col.table3] + [k[1] for k in col.table3_rollout] + list(paper.VARIANTS),
    )
    hops_list = _table3_hops(col)
    maps = list(paper.MAP_TYPES)
    extra_ds = _ordered(
        [], [k[0] for k in col.table3 if k[0] not in paper.TABLE3_DATASET_OF_MAP.values()]
    )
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
    rows = []
    for h in hops_list:
        for v in variants:
            label = paper.PAPER_VARIANT_NAMES.get(v, v)
            if len(hops_list) > 1 or h != paper.TABLE3_HOPS:
                label += f" (hop {DASH if h is None else h})"
            row = [label]

            def acc_cell(ds: str, v=v, h=h) -> str:
                g, st, fb = _table3_acc(col, ds, v, h)
                text = _fmt(st.best if st else None)
                if fb:
                    text += FALLBACK_MARK
                return _ours_text(text, g, notes)

            for mt in maps:
                ds = paper.TABLE3_DATASET_OF_MAP[mt]
                row.append(_pair(acc_cell(ds), paper.table3(ds, v, h)))
                g, fb = _table3_roll(col, mt, v, h)
                pr = paper.table3_rollout(mt, v, h) or {}
                mark = FALLBACK_MARK if fb else ""
                ft = _metric_text(g, "flowtime_increase_success", True, notes)
                sr = _metric_text(g, "success_rate", False, notes)
                if fb:
                    ft, sr = (x if x == DASH else x + mark for x in (ft, sr))
                row.append(_pair(ft, pr.get("flowtime_increase"), True))
                row.append(_pair(sr, pr.get("success_rate")))
            row += [acc_cell(ds) for ds in extra_ds]
            rows.append(row)
    lines += _md_table(header, rows)
    detail = []
    datasets3 = _ordered([], (k[0] for k in col.table3))
    for (ds, v, h), g in sorted(
        col.table3.items(), key=lambda kv: _paper_order(kv[0], (datasets3, variants, hops_list))
    ):
        st = g.accuracy()
        if st is None:
            continue
        detail.append(
            [
                ds,
                paper.PAPER_VARIANT_NAMES.get(v, v),
                DASH if h is None else str(h),
                f"{st.best:.3f}",
                f"{st.mean:.3f} ± {st.std:.3f}",
                f"[{st.low:.3f}–{st.high:.3f}]",
                str(st.n),
                _fmt(paper.table3(ds, v, h)),
            ]
        )
    if detail:
        lines += ["", "Table III over seeds:", ""]
        lines += _md_table(
            ["data set", "variant", "hops", "best", "mean ± std", "min–max", "seeds", "paper"],
            detail,
        )
    return [*lines, ""]


SPEED_SKIP_KEYS: frozenset[str] = frozenset({"config", "meta", "threads"})
"""Keys of a speed cell's ``figures`` that are provenance, not figures (not listed)."""

SPEED_MAX_LINES: int = 200
"""At most this many lines per speed cell (the rest stay in ``results.json``)."""

_LABEL_KEYS = ("name", "model", "dataset", "check", "num_workers")


def _fmt_figure(v: Any) -> str:
    """A figure's value: ``pass``/``FAIL`` for booleans, 6 significant digits for floats."""
    if isinstance(v, bool):
        return "pass" if v else "FAIL"
    if isinstance(v, int):
        return str(v)
    n = _num(v)
    if n is not None:
        return f"{n:.6g}"
    if isinstance(v, dict | list):
        return json.dumps(v, default=str)
    return str(v).replace("\n", " ")


def _flatten_figures(prefix: str, obj: Any) -> list[tuple[str, str]]:
    """``(dotted name, value)`` pairs of a (nested) speed ``figures`` object.

    Dicts recurse (``a.b``), skipping :data:`SPEED_SKIP_KEYS`; a list of dicts is named
    by each item's ``name``/``model``/``dataset``/``check`` (``rows[geognn].hops``); a check
    (an item with ``pass``) becomes one line ``value (target): pass|FAIL``.
    """
    if isinstance(obj, dict):
        out = []
        for k, v in obj.items():
            if str(k) in SPEED_SKIP_KEYS:
                continue
            out += _flatten_figures(f"{prefix}.{k}" if prefix else str(k), v)
        return out
    if isinstance(obj, list) and obj and all(isinstance(x, dict) for x in obj):
        out = []
        for i, item in enumerate(obj):
            label_key = next((k for k in _LABEL_KEYS if k in item), None)
            label = str(item[label_key]) if label_key else str(i)
            if "model" in item and "hops" in item and label_key == "model":
                label = f"{label}/h{item['hops']}"
            name = f"{prefix}[{label}]"
            if "pass" in item:
                parts = [_fmt_figure(item[k]) for k in ("value",) if k in item]
                parts += [f"({item['target']})"] if "target" in item else []
                parts.append(_fmt_figure(bool(item["pass"])))
                out.append((name, " ".join(parts)))
                continue
            rest = {k: v for k, v in item.items() if k != label_key}
            out += _flatten_figures(name, rest)
        return out
    if isinstance(obj, list):
        return [(prefix, ", ".join(_fmt_figure(x) for x in obj))]
    return [(prefix, _fmt_figure(obj))]


def _speed_md(col: _Collected, notes: _Footnotes) -> list[str]:
    lines = [
        "## Speed",
        "",
        "`name: figure = value` (nested figures flattened; provenance keys "
        f"{', '.join(sorted(SPEED_SKIP_KEYS))} left out, see `results.json`).",
        "",
    ]
    if not col.speed:
        return [*lines, f"{DASH} (no speed cells in this run)", ""]
    for c in col.speed:
        name = str(c.get("name") or c.get("key") or "?")
        if not _ok(c):
            lines.append(f"- {name}: failed {notes.mark(c)}")
            continue
        figures = c.get("figures")
        pairs = _flatten_figures("", figures) if isinstance(figures, dict) else []
        if not pairs:
            lines.append(f"- {name}: {DASH} (no figures)")
            continue
        lines += [f"- {name}: {k} = {v}" for k, v in pairs[:SPEED_MAX_LINES]]
        if len(pairs) > SPEED_MAX_LINES:
            lines.append(f"- {name}: … {len(pairs) - SPEED_MAX_LINES} more in results.json")
    return [*lines, ""]


def render_markdown(results: dict) -> str:
    """The content of ``tables.md`` for ``results`` (see the module docstring)."""
    results = results if isinstance(results, dict) else {}
    col = _collect(results)
    notes = _Footnotes()
    lines = _header(results, col)
    lines += _table1_md(col, notes)
    lines += _table2_md(col, notes)
    lines += _table3_md(col, notes)
    lines += _speed_md(col, notes)
    failed_other = [c for c in col.other if _failed(c)]
    for c in failed_other:
        notes.mark(c)
    lines += ["## Failed cells", ""]
    if notes.items:
        lines += [f"- [{n}] `{key}`: {err}" for key, (n, err) in notes.items.items()]
    else:
        lines.append("None.")
    if col.other:
        keys = ", ".join(f"`{c.get('key', '?')}`" for c in col.other)
        lines += ["", f"Cells not shown in any table: {keys}"]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- plots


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
    import numpy as np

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
    from matplotlib.figure import Figure

    cols = max(1, n_panels)
    fig = Figure(figsize=(max(6.0, panel_w * cols), panel_h * rows + 0.4))
    axes = fig.subplots(rows, cols, squeeze=False)
    return fig, axes


def _acc_bar(st: SeedStats, paper_value: float | None) -> _Bar:
    if st.n > 1:
        return _Bar(st.best, st.low, st.high, st.mean, paper_value)
    return _Bar(st.best, paper=paper_value)


def _plot_table1(col: _Collected, path: Path) -> Path | None:
    data: dict[str, dict] = {}
    for (ds, m, h), g in col.table1.items():
        st = g.accuracy()
        if st is not None:
            data.setdefault(ds, {})[(m, h)] = _acc_bar(st, paper.table1(ds, m, h))
    datasets = _ordered(paper.DATASETS, data)
    if not datasets:
        return None
    fig, axes = _new_figure(len(datasets))
    for ax, ds in zip(axes[0], datasets):
        bars = data[ds]
        models = _ordered(paper.MODELS, (k[0] for k in bars))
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


def _plot_table2(col: _Collected, path: Path) -> Path | None:
    specs = [
        ("success_rate", "success rate", False, "success_rate"),
        ("flowtime_increase_success", "flowtime increase (reached) %", True, "flowtime_increase"),
    ]
    data: dict[tuple[str, str], dict] = {}
    expert: dict[tuple[str, str], float] = {}
    for (mt, m, h), g in col.table2.items():
        for name, _, pct, pkey in specs:
            v = g.metric(name)
            if v is None:
                continue
            scale = 100.0 if pct else 1.0
            if m == _EXPERT:
                expert[(mt, name)] = v[0] * scale
                continue
            p = (paper.table2(mt, m, h) or {}).get(pkey)
            data.setdefault((mt, name), {})[(paper.PAPER_MODEL_NAMES.get(m, m), h)] = _Bar(
                v[0] * scale,
                None if v[1] is None else v[1] * scale,
                None if v[2] is None else v[2] * scale,
                None,
                None if p is None else p * scale,
            )
    maps = _ordered(paper.MAP_TYPES, {k[0] for k in list(data) + list(expert)})
    if not maps:
        return None
    fig, axes = _new_figure(len(maps), rows=2)
    for j, mt in enumerate(maps):
        for i, (name, ylabel, _, _) in enumerate(specs):
            ax = axes[i][j]
            bars = data.get((mt, name), {})
            models = _ordered(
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


def _plot_table3(col: _Collected, path: Path) -> Path | None:
    panels: list[tuple[str, str, dict]] = []
    hops_list = _table3_hops(col)
    datasets = _ordered(
        [paper.TABLE3_DATASET_OF_MAP[m] for m in paper.MAP_TYPES], (k[0] for k in col.table3)
    )
    variants = _ordered(
        (*paper.VARIANTS, "fourier"),
        [k[1] for k in col.table3] + [k[1] for k in col.table3_rollout] + list(paper.VARIANTS),
    )
    for ds in datasets:
        bars = {}
        for v in variants:
            for h in hops_list:
                g, st, fb = _table3_acc(col, ds, v, h)
                if st is not None:
                    bars[(_variant_label(v, fb), h)] = _acc_bar(st, paper.table3(ds, v, h))
        if bars:
            panels.append((f"{ds} — accuracy", "test accuracy (best seed)", bars))
    if col.table3_rollout:
        for mt in _ordered(paper.MAP_TYPES, (k[0] for k in col.table3_rollout)):
            for name, pkey, label, scale in (
                ("success_rate", "success_rate", "success rate", 1.0),
                ("flowtime_increase_success", "flowtime_increase", "FT (reached) %", 100.0),
            ):
                bars = {}
                for v in variants:
                    for h in hops_list:
                        g, fb = _table3_roll(col, mt, v, h)
                        m = g.metric(name) if g else None
                        if m is None:
                            continue
                        p = (paper.table3_rollout(mt, v, h) or {}).get(pkey)
                        bars[(_variant_label(v, fb), h)] = _Bar(
                            m[0] * scale,
                            None if m[1] is None else m[1] * scale,
                            None if m[2] is None else m[2] * scale,
                            None,
                            None if p is None else p * scale,
                        )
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


# --------------------------------------------------------------------------- entry points


def write_report(results: dict, out_dir: str | os.PathLike) -> list[Path]:
    """Write ``tables.md`` and the PNG plots of ``results`` into ``out_dir``.

    Args:
        results: the harness's ``results.json`` content (partial files are fine).
        out_dir: directory to write into (created if needed).

    Returns:
        The paths written: ``tables.md`` first, then each plot that had data
        (``table1_accuracy.png``, ``table2_sr_ft.png``, ``table3_ablation.png``). A plot
        that fails to render is skipped with a warning; ``tables.md`` is always written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = results if isinstance(results, dict) else {}
    md = out / "tables.md"
    md.write_text(render_markdown(results), encoding="utf-8")
    written = [md]
    col = _collect(results)
    for fn, name in (
        (_plot_table1, "table1_accuracy.png"),
        (_plot_table2, "table2_sr_ft.png"),
        (_plot_table3, "table3_ablation.png"),
    ):
        try:
            p = fn(col, out / name)
        except Exception as error:  # a plot must never sink the report
            import warnings

            warnings.warn(f"{name} not written: {error!r}", stacklevel=2)
            p = None
        if p is not None:
            written.append(p)
    return written


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m mrpp_agents.bench.report results.json [out_dir]``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, help="results.json written by `mrpp bench`")
    parser.add_argument("out_dir", type=Path, nargs="?", help="default: the results' folder")
    args = parser.parse_args(argv)
    results = json.loads(args.results.read_text(encoding="utf-8"))
    for p in write_report(results, args.out_dir or args.results.parent):
        print(p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
