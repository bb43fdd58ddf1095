"""Per-robot reward shaping (see :class:`mrpp_env.config.RewardConfig` for the formula)."""

from __future__ import annotations

import numpy as np

from mrpp_env.config import RewardConfig


def shaped_rewards(
    weights: RewardConfig,
    distance_before: np.ndarray,
    distance_after: np.ndarray,
    reached: np.ndarray,
    collided: np.ndarray,
    revisited: np.ndarray | None = None,
) -> np.ndarray:
    """Rewards of the robots that were live during a step.

    Args:
        weights: the reward weights.
        distance_before: (K,) geodesic distance to goal before the step, metres.
        distance_after: (K,) the same after the step.
        reached: (K,) bool, the goal was reached in this step.
        collided: (K,) bool, a contact disturbed the commanded move.
        revisited: (K,) bool, moved back onto a recent position (:func:`revisited`;
            ``None``: none did).

    Returns:
        (K,) float64 rewards. Progress counts only where both distances are finite (a
        robot pushed somewhere the planner cannot reach gets no progress term).
    """
    before = np.asarray(distance_before, dtype=np.float64)
    after = np.asarray(distance_after, dtype=np.float64)
    finite = np.isfinite(before) & np.isfinite(after)
    progress = np.where(finite, before - np.where(finite, after, 0.0), 0.0)
    return (
        weights.progress * progress
        + weights.goal * np.asarray(reached, dtype=np.float64)
        - weights.collision * np.asarray(collided, dtype=np.float64)
        - weights.time
        - weights.revisit * (0.0 if revisited is None else np.asarray(revisited, np.float64))
    )


def revisited(trajectory: list[np.ndarray], step: float, window: int) -> bool:
    """Did the robot of ``trajectory`` (its positions so far, the newest last, metres)
    move in its last step and end within ``step / 2`` of its position 2 to ``window``
    steps before? (:class:`~mrpp_env.config.RewardConfig`, ``revisit``)"""
    if len(trajectory) < 3:
        return False
    now = trajectory[-1]
    near = step / 2
    if np.hypot(*(now - trajectory[-2])) <= near:
        return False
    earlier = np.asarray(trajectory[-1 - window : -2])
    return bool((np.hypot(*(earlier - now).T) < near).any())
