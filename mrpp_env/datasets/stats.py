"""Data set report: label distribution, neighbour counts, robot–goal distances, label
ambiguity and the information ceiling.

``mrpp dataset-stats DIR`` writes ``DIR/stats.json``, ``DIR/stats.md`` and (when
matplotlib is installed) ``DIR/stats.png`` with three panels per split: expert-label
histogram (0–7 directions, 8 stop), histogram of the number of live neighbours within
r_COM per live robot, and histogram of the robot–goal geodesic distance at the snapshot
(for ``source="snapshot"`` data sets this is the start–goal distance). Per split it also
gives the share of labels whose runner-up move costs within 2 cm / 5 cm of the best
(exact-match accuracy cannot tell those apart), and, on the test split, the information
ceiling (:mod:`mrpp_env.datasets.ceiling`: the expert's label recovered from the
obstacles the robot / its 1-hop / 2-hop neighbours see, with the exact and the observed
goal) over ``ceiling_labels`` robots.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from mrpp_env.datasets.reader import DatasetReader
from mrpp_env.datasets.writer import SPLITS

DISTANCE_BIN_M = 1.0
"""Width of the distance histogram bins, metres."""


AMBIGUITY_M: tuple[float, ...] = (0.02, 0.05)
"""Runner-up margins (metres) of the label-ambiguity shares."""


def dataset_stats(root: str | os.PathLike, ceiling_labels: int = 1000) -> dict[str, Any]:
    """Statistics of every split of the data set in ``root`` (reads all shards);
    ``ceiling_labels=0`` skips the information ceiling."""
    reader = DatasetReader(root)
    cfg = reader.config
    n_bins = int(np.ceil(cfg.arena_size * np.sqrt(2) * 2 / DISTANCE_BIN_M))
    out: dict[str, Any] = {
        "dataset": reader.manifest["dataset"],
        "source": reader.manifest["source"],
        "seed": reader.manifest["seed"],
        "distance_bin_m": DISTANCE_BIN_M,
        "splits": {},
    }
    for split in SPLITS:
        labels = np.zeros(cfg.n_actions, dtype=np.int64)
        degree = np.zeros(cfg.n_robots, dtype=np.int64)
        distance = np.zeros(n_bins, dtype=np.int64)
        ambiguous = np.zeros(len(AMBIGUITY_M), dtype=np.int64)
        for entry in reader.shards(split):
            arrays = reader.load_shard(entry)
            active = arrays["active"]
            labels += np.bincount(arrays["labels"][active].astype(np.int64), minlength=len(labels))
            pos = arrays["positions"]
            gap = np.linalg.norm(pos[:, :, None] - pos[:, None, :], axis=-1)
            link = (gap < cfg.r_com) & active[:, :, None] & active[:, None, :]
            link &= ~np.eye(cfg.n_robots, dtype=bool)[None]
            degree += np.bincount(link.sum(axis=2)[active], minlength=len(degree))
            d = arrays["distance"][active]
            d = d[np.isfinite(d)]
            idx = np.minimum((d / DISTANCE_BIN_M).astype(np.int64), n_bins - 1)
            distance += np.bincount(idx, minlength=n_bins)
            moves = np.sort(arrays["costs"][active][:, :8].astype(np.float64), axis=1)
            ambiguous += [(moves[:, 1] - moves[:, 0] <= m).sum() for m in AMBIGUITY_M]
        robots = int(labels.sum())
        out["splits"][split] = {
            "snapshots": reader.split_size(split),
            "robots": robots,
            "label_histogram": labels.tolist(),
            "degree_histogram": degree.tolist(),
            "median_degree": _median(degree),
            "mean_degree": float((degree * np.arange(len(degree))).sum() / max(1, robots)),
            "distance_histogram": np.trim_zeros(distance, "b").tolist(),
            "runner_up_within_m": {
                f"{m:g}": float(c / max(1, robots)) for m, c in zip(AMBIGUITY_M, ambiguous)
            },
        }
    if ceiling_labels:
        from mrpp_env.datasets.ceiling import information_ceiling

        out["ceiling"] = information_ceiling(root, "test", labels=ceiling_labels).to_json()
    return out


def _median(histogram: np.ndarray) -> float:
    total = histogram.sum()
    if total == 0:
        return float("nan")
    return float(np.searchsorted(np.cumsum(histogram), total / 2))


def write_report(root: str | os.PathLike, ceiling_labels: int = 1000) -> list[Path]:
    """Write ``stats.json``, ``stats.md`` and ``stats.png`` (if matplotlib is there)
    into ``root``; returns the paths written."""
    root = Path(root)
    stats = dataset_stats(root, ceiling_labels)
    paths = [root / "stats.json", root / "stats.md"]
    paths[0].write_text(json.dumps(stats, indent=1) + "\n")
    paths[1].write_text(_markdown(stats))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return paths
    splits = [s for s in SPLITS if stats["splits"][s]["robots"]]
    fig, axes = plt.subplots(len(splits), 3, figsize=(12, 3 * len(splits)), squeeze=False)
    for row, split in zip(axes, splits):
        s = stats["splits"][split]
        row[0].bar(range(len(s["label_histogram"])), s["label_histogram"])
        row[0].set(title=f"{split}: expert labels", xlabel="action (8 = stop)")
        row[1].bar(range(len(s["degree_histogram"])), s["degree_histogram"])
        row[1].set(title=f"{split}: neighbours within r_COM", xlabel="count")
        hist = s["distance_histogram"]
        row[2].bar(np.arange(len(hist)) * DISTANCE_BIN_M, hist, width=DISTANCE_BIN_M, align="edge")
        row[2].set(title=f"{split}: robot–goal geodesic distance", xlabel="m")
    fig.suptitle(f"{stats['dataset']} ({stats['source']}, seed {stats['seed']})")
    fig.tight_layout()
    png = root / "stats.png"
    fig.savefig(png, dpi=80)
    plt.close(fig)
    return [*paths, png]


def _markdown(stats: dict[str, Any]) -> str:
    lines = [
        f"# {stats['dataset']} — source {stats['source']}, seed {stats['seed']}",
        "",
        "| split | snapshots | robots | median / mean neighbours | runner-up within 2 / 5 cm "
        "| labels 0..8 (share) |",
        "|---|---|---|---|---|---|",
    ]
    for split, s in stats["splits"].items():
        total = max(1, s["robots"])
        shares = " ".join(f"{c / total:.2f}" for c in s["label_histogram"])
        tie = s["runner_up_within_m"]
        lines.append(
            f"| {split} | {s['snapshots']} | {s['robots']} | "
            f"{s['median_degree']:g} / {s['mean_degree']:.2f} | "
            f"{tie['0.02']:.1%} / {tie['0.05']:.1%} | {shares} |"
        )
    if stats.get("ceiling", {}).get("labels"):
        lines += ["", *ceiling_markdown(stats["ceiling"])]
    return "\n".join(lines) + "\n"


def ceiling_markdown(ceiling: dict[str, Any]) -> list[str]:
    """The information-ceiling table (accuracy [95 % CI over worlds]) as Markdown lines."""
    from mrpp_env.datasets.ceiling import GOALS, KNOWLEDGE

    def cell(key: str) -> str:
        m = ceiling["agreement"][key]["accuracy"]
        return f"{m['value']:.3f} [{m['ci_low']:.3f}, {m['ci_high']:.3f}]"

    lines = [
        f"Information ceiling (test split, {ceiling['labels']} labels from "
        f"{ceiling['worlds']} worlds): share of expert labels the same planner recovers "
        "knowing only what the robot / its team sees",
        "",
        "| goal | " + " | ".join(KNOWLEDGE) + " |",
        "|---|" + "---|" * len(KNOWLEDGE),
    ]
    for goal in GOALS:
        lines.append(f"| {goal} | " + " | ".join(cell(f"{k}/{goal}") for k in KNOWLEDGE) + " |")
    lines += ["", "Headroom of communication (h hops − own view, paired):", ""]
    for key, m in ceiling.get("headroom", {}).items():
        lines.append(
            f"- {key}: {100 * m['value']:+.1f} points [{100 * m['ci_low']:+.1f}, "
            f"{100 * m['ci_high']:+.1f}]"
        )
    return lines
