"""How do robots fail in closed loop? Wandering (kept moving, never arrived) or stalling.

Command (the figures of the README's RL section)::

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
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from mrpp_env import EnvConfig


def failure_modes(report: dict, wander: float, stall: float) -> dict[str, float]:
    """The shares of failed robots that wandered / stalled, and median expert lengths."""
    default = EnvConfig()
    longest = report.get("max_cycles", default.max_cycles) * default.l_step
    rows = report["per_map"]
    reached = np.concatenate([np.asarray(m["reached"], dtype=bool) for m in rows])
    path = np.concatenate([np.asarray(m["path_length"], dtype=float) for m in rows])
    expert = np.concatenate([np.asarray(m["expert_length"], dtype=float) for m in rows])
    failed = ~reached
    n_failed = int(failed.sum())
    share = (lambda mask: float(mask[failed].mean())) if n_failed else (lambda mask: float("nan"))
    return {
        "robots": int(len(reached)),
        "failed": n_failed,
        "wandered": share(path >= wander * longest),
        "stalled": share(path < stall * longest),
        "expert_m_failed": float(np.median(expert[failed])) if n_failed else float("nan"),
        "expert_m_succeeded": float(np.median(expert[reached])) if reached.any() else float("nan"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("reports", nargs="+", type=Path, help="evaluation JSON files")
    parser.add_argument("--wander", type=float, default=0.8)
    parser.add_argument("--stall", type=float, default=0.2)
    args = parser.parse_args()
    print(
        f"| report | robots | failed | wandered (path ≥ {args.wander:g} × longest) | "
        f"stalled (< {args.stall:g} ×) | median expert m, failed / succeeded |"
    )
    print("|---|---|---|---|---|---|")
    for path in args.reports:
        r = failure_modes(json.loads(path.read_text()), args.wander, args.stall)
        print(
            f"| {path} | {r['robots']} | {r['failed']} | {r['wandered']:.1%} | "
            f"{r['stalled']:.1%} | {r['expert_m_failed']:.1f} / {r['expert_m_succeeded']:.1f} |"
        )


if __name__ == "__main__":
    main()
