"""How do robots fail in closed loop? Wandering (kept moving, never arrived) or stalling.

Command (the failure anatomy in ``results/finetune_gain/REPORT.md``)::

    python benchmarks/failure_modes.py results/finetune_gain/cnn_shield/eval_bc.json \\
        results/finetune_gain/geognn_shield/eval_bc.json

Reads evaluation reports (``EvaluationResult.to_json`` with ``per_map``: the
``eval_*.json`` files that ``benchmarks/finetune_gain.py`` caches, or ``mrpp evaluate
--json``) and, over every robot that did not reach its goal, prints the share whose
path covered at least ``--wander`` of the longest possible path (``max_cycles`` ×
``l_step``; default 0.8: the robot kept moving almost every step), the share that
covered under ``--stall`` of it (default 0.2: it stopped early, blocked or parked by the
safety layer), and the median expert path length of failed and of successful robots
(long routes fail more). A report written without ``max_cycles`` is read with the
default env's 100 steps of 0.5 m.

*By detour* (the second table): the failure rate of robots grouped by their route's
detour, ``expert_length / |goal − start|`` (1: the goal is in a straight line; > 1: the
shortest path bends round obstacles). The starts and goals are regenerated from the
report's ``map_type``, ``seed`` and ``maps`` with the default env otherwise
(:func:`mrpp_agents.evaluation.worlds.evaluation_layouts`, what ``mrpp evaluate`` and
``benchmarks/finetune_gain.py`` run); a report of another team size is refused.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from mrpp_agents.bench.anatomy import STALL, WANDER, path_shares
from mrpp_agents.evaluation.worlds import evaluation_layouts
from mrpp_env import EnvConfig

DETOUR_BINS: tuple[float, ...] = (1.0, 1.02, 1.1, 1.3, float("inf"))
"""Edges of the detour groups of :func:`failure_by_detour`."""


def robot_column(report: dict, key: str, dtype: type) -> np.ndarray:
    """(robots,) values of the per-map field ``key``, every map's robots in order."""
    return np.concatenate([np.asarray(m[key], dtype=dtype) for m in report["per_map"]])


def failure_modes(report: dict, wander: float, stall: float) -> dict[str, float]:
    """The shares of failed robots that wandered / stalled, and median expert lengths."""
    default = EnvConfig()
    longest = report.get("max_cycles", default.max_cycles) * default.l_step
    reached = robot_column(report, "reached", bool)
    path = robot_column(report, "path_length", float)
    expert = robot_column(report, "expert_length", float)
    failed = ~reached
    n_failed = int(failed.sum())
    return {
        "robots": int(len(reached)),
        "failed": n_failed,
        **path_shares(path, failed, longest, wander, stall),
        "expert_m_failed": float(np.median(expert[failed])) if n_failed else float("nan"),
        "expert_m_succeeded": float(np.median(expert[reached])) if reached.any() else float("nan"),
    }


def straight_distances(report: dict) -> np.ndarray:
    """(robots,) start-to-goal distances, metres, of the report's worlds in its order."""
    config = EnvConfig(map_type=report["map_type"])
    layouts = evaluation_layouts(config, len(report["per_map"]), report.get("seed", 0))
    for k, (layout, row) in enumerate(zip(layouts, report["per_map"])):
        if len(layout.starts) != len(row["reached"]):
            raise ValueError(
                f"failure_modes: map {k} of the report has {len(row['reached'])} robots, the "
                f"default env {len(layout.starts)}: the worlds cannot be regenerated"
            )
    return np.concatenate([np.hypot(*(lay.goals - lay.starts).T) for lay in layouts])


def failure_by_detour(
    report: dict, straight: np.ndarray, bins: tuple[float, ...] = DETOUR_BINS
) -> list[dict[str, float]]:
    """Per detour group ``[bins[j], bins[j+1])``: robots, failure rate and share of all
    failures (``straight``: :func:`straight_distances`)."""
    reached = robot_column(report, "reached", bool)
    expert = robot_column(report, "expert_length", float)
    detour = expert / np.maximum(straight, 1e-9)
    failed = ~reached
    groups = []
    for low, high in zip(bins[:-1], bins[1:]):
        member = (detour >= low) & (detour < high)
        n = int(member.sum())
        groups.append(
            {
                "low": low,
                "high": high,
                "robots": n,
                "failure_rate": float(failed[member].mean()) if n else float("nan"),
                "share_of_failures": float(failed[member].sum() / max(failed.sum(), 1)),
            }
        )
    return groups


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("reports", nargs="+", type=Path, help="evaluation JSON files")
    parser.add_argument("--wander", type=float, default=WANDER)
    parser.add_argument("--stall", type=float, default=STALL)
    args = parser.parse_args()
    print(
        f"| report | robots | failed | wandered (path ≥ {args.wander:g} × longest) | "
        f"stalled (< {args.stall:g} ×) | median expert m, failed / succeeded |"
    )
    print("|---|---|---|---|---|---|")
    reports = {path: json.loads(path.read_text()) for path in args.reports}
    for path, report in reports.items():
        r = failure_modes(report, args.wander, args.stall)
        print(
            f"| {path} | {r['robots']} | {r['failed']} | {r['wandered']:.1%} | "
            f"{r['stalled']:.1%} | {r['expert_m_failed']:.1f} / {r['expert_m_succeeded']:.1f} |"
        )
    groups = [f"[{lo:g}, {hi:g})" for lo, hi in zip(DETOUR_BINS[:-1], DETOUR_BINS[1:])]
    print("\nFailure rate (share of all failures) by detour = expert path / straight line:\n")
    print("| report | " + " | ".join(groups) + " |")
    print("|---|" + "---|" * len(groups))
    straight: dict[tuple, np.ndarray] = {}
    for path, report in reports.items():
        key = (report["map_type"], report.get("seed", 0), len(report["per_map"]))
        if key not in straight:
            straight[key] = straight_distances(report)
        cells = [
            f"{g['failure_rate']:.1%} ({g['share_of_failures']:.0%}, n={g['robots']})"
            for g in failure_by_detour(report, straight[key])
        ]
        print(f"| {path} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
