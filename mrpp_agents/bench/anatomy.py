"""The failure anatomy of closed-loop episodes: how the robots that miss their goal fail.

One definition for every benchmark that reports it (issue 29's "failure anatomy before
and after"; ``benchmarks/memory_gain.py``, ``benchmarks/execution_holds.py``,
``benchmarks/failure_modes.py`` and :func:`mrpp_agents.bench.dagger_budget.compare`):

* a failed robot **wandered** if its path covered at least :data:`WANDER` of the longest
  possible path (``max_cycles · l_step`` metres: it kept moving almost every step and
  never arrived — oscillation and detours);
* it **stalled** if its path covered under :data:`STALL` of it (stopped early: blocked,
  parked by the safety layer, or a stop action);
* the rest moved part of the episode (neither).

Beside them: success rate, all robots home, the revisit rate
(:func:`mrpp_env.metrics.revisit_rate`, the measure of ``RewardConfig.revisit``) and the
median expert path length of the failed and of the successful robots (long routes, the
ones that bend round obstacles, fail more).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mrpp_env.metrics import EpisodeRecord, revisit_rate

__all__ = ["STALL", "WANDER", "failure_anatomy", "path_shares"]

WANDER = 0.8
"""A failed robot that covered at least this share of ``max_cycles · l_step`` wandered."""

STALL = 0.2
"""A failed robot that covered under this share of ``max_cycles · l_step`` stalled."""


def path_shares(
    path: np.ndarray,
    failed: np.ndarray,
    longest: float,
    wander: float = WANDER,
    stall: float = STALL,
) -> dict[str, float]:
    """Shares of the failed robots (``failed``: (R,) bool) whose ``path`` ((R,) metres)
    covered at least ``wander`` / under ``stall`` of ``longest`` metres (NaN without a
    failed robot)."""
    if not failed.any():
        return {"wandered": float("nan"), "stalled": float("nan")}
    return {
        "wandered": float((path[failed] >= wander * longest).mean()),
        "stalled": float((path[failed] < stall * longest).mean()),
    }


def failure_anatomy(records: Sequence[EpisodeRecord], l_step: float) -> dict[str, float]:
    """The anatomy of ``records`` (episodes of one policy; ``l_step`` in metres).

    Returns ``success_rate``, ``all_home`` (share of episodes with every robot home),
    ``revisit_rate``, ``robots``, ``failed`` (robots), ``wandered`` / ``stalled`` (shares
    of the failed robots, module docstring) and ``median_expert_m_failed`` /
    ``median_expert_m_reached`` (metres; NaN when a side is empty).
    """
    if not records:
        raise ValueError("failure_anatomy: records is empty")
    reached = np.concatenate([r.reached for r in records]).astype(bool)
    path = np.concatenate([r.path_length for r in records]).astype(float)
    expert = np.concatenate([r.expert_length for r in records]).astype(float)
    longest = records[0].max_cycles * l_step
    failed = ~reached

    def median(mask: np.ndarray) -> float:
        return float(np.median(expert[mask])) if mask.any() else float("nan")

    return {
        "success_rate": float(reached.mean()),
        "all_home": float(np.mean([r.reached.all() for r in records])),
        "revisit_rate": revisit_rate(records),
        "robots": int(len(reached)),
        "failed": int(failed.sum()),
        **path_shares(path, failed, longest),
        "median_expert_m_failed": median(failed),
        "median_expert_m_reached": median(reached),
    }
