"""Swept-disc clearance tests of the safe sequential execution (rule 1's and rule 2's
geometry; :mod:`mrpp_agents.policies.safety`). Metres, the robot's world-aligned frame.
"""

from __future__ import annotations

import numpy as np

from mrpp_agents.policies.protocol import N_ACTIONS, STOP_ACTION
from mrpp_env.config import EnvConfig
from mrpp_env.geometry import ACTION_DIRECTIONS

__all__ = ["lidar_clear_moves", "origin_to_segments"]

_EPS = 1e-6  # metres: float32 observations, exact-contact slack
_TEAMMATE_HIT_SLACK = 5e-3  # metres: a lidar hit this close to a teammate's disc is the teammate


def _segment_distance(points: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Distance from each point to each segment ``[0, end]``.

    Args:
        points: (P, 2) metres.
        ends: (A, 2) metres, segment end points (start at the origin).

    Returns:
        (A, P) metres.
    """
    length2 = np.einsum("ad,ad->a", ends, ends)  # (A,)
    dot = ends @ points.T  # (A, P)
    t = np.clip(dot / np.maximum(length2, 1e-300)[:, None], 0.0, 1.0)
    closest = t[..., None] * ends[:, None, :]  # (A, P, 2)
    return np.hypot(*(points[None] - closest).transpose(2, 0, 1))


def origin_to_segments(starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Distance from the origin to each segment ``[starts[...], ends[...]]``.

    Args:
        starts, ends: (..., 2) metres (broadcast against each other).

    Returns:
        (...) metres.
    """
    starts, ends = np.broadcast_arrays(starts, ends)
    d = ends - starts
    length2 = np.einsum("...d,...d->...", d, d)
    t = np.clip(-np.einsum("...d,...d->...", starts, d) / np.maximum(length2, 1e-300), 0.0, 1.0)
    closest = starts + t[..., None] * d
    return np.hypot(closest[..., 0], closest[..., 1])


def lidar_clear_moves(
    lidar: np.ndarray,
    config: EnvConfig,
    margin: float,
    exclude: np.ndarray | None = None,
) -> np.ndarray:
    """Which moves keep clear of the points a robot's lidar hits (rule 1's geometry).

    A move ``a`` sweeps the robot centre along ``[0, l_step·u_a]``; it is blocked when a
    hit point ``p`` (ray ``k`` at angle ``2·pi·k/R``, range < ``lidar_range``) has
    ``dist(p, segment) < min(robot_radius + margin, |p|)`` (a robot in contact may still
    move away).

    Args:
        lidar: (R,) ranges in metres.
        config: the env config (``l_step``, ``robot_radius``, ``lidar_range``).
        margin: clearance in metres beyond ``robot_radius``.
        exclude: optional (K, 2) offsets of discs (teammates) whose hits are ignored.

    Returns:
        (9,) bool, True where the move is clear; stop is always True.
    """
    ranges = np.asarray(lidar, dtype=np.float64)
    reach = config.l_step + config.robot_radius + margin
    hit = ranges < min(config.lidar_range * (1.0 - 1e-6), reach + _EPS)
    ok = np.ones(N_ACTIONS, dtype=bool)
    if not hit.any():
        return ok
    angles = np.flatnonzero(hit) * (2.0 * np.pi / len(ranges))
    points = ranges[hit, None] * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    if exclude is not None and len(exclude):
        gap = np.hypot(*(points[:, None, :] - exclude[None, :, :]).transpose(2, 0, 1))
        points = points[~(gap < config.robot_radius + _TEAMMATE_HIT_SLACK).any(axis=1)]
        if not len(points):
            return ok
    limit = np.minimum(config.robot_radius + margin, np.hypot(*points.T)) - _EPS
    moves = ACTION_DIRECTIONS[:STOP_ACTION] * config.l_step
    dist = _segment_distance(points, moves)  # (8, P)
    ok[:STOP_ACTION] = ~(dist < limit[None, :]).any(axis=1)
    return ok
