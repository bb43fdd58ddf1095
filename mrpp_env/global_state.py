"""The global state vector of :meth:`mrpp_env.env.MRPPParallelEnv.state` (for
centralised critics) and its space.

Layout, float32: per robot ``(x, y, goal_x, goal_y, active)`` (metres, 1.0 while live),
then per obstacle ``(x, y, length, width, cos θ, sin θ)`` (metres; the rectangle's centre,
size and heading), robots first, each in index order.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from mrpp_env.config import EnvConfig

__all__ = ["global_state", "state_space"]


def state_space(config: EnvConfig) -> spaces.Box:
    """The ``Box`` of :func:`global_state` vectors of worlds of ``config``."""
    w = config.arena_size
    n, m = config.n_robots, config.n_obstacles
    robot_low = np.tile([0.0, 0.0, 0.0, 0.0, 0.0], n)
    robot_high = np.tile([w, w, w, w, 1.0], n)
    big = 2.0 * w
    obstacle_low = np.tile([-big, -big, 0.0, 0.0, -1.0, -1.0], m)
    obstacle_high = np.tile([big, big, big, big, 1.0, 1.0], m)
    return spaces.Box(
        np.concatenate([robot_low, obstacle_low]).astype(np.float32),
        np.concatenate([robot_high, obstacle_high]).astype(np.float32),
        dtype=np.float32,
    )


def global_state(
    positions: np.ndarray, goals: np.ndarray, active: np.ndarray, obstacles: np.ndarray
) -> np.ndarray:
    """(5·N + 6·M,) float32 state of robots (N, 2) / (N, 2) / (N,) bool and obstacles
    (M, 5) ``(x, y, length, width, angle)`` (module layout)."""
    robots = np.column_stack([positions, goals, active.astype(np.float64)])
    rows = np.column_stack([obstacles[:, :4], np.cos(obstacles[:, 4]), np.sin(obstacles[:, 4])])
    return np.concatenate([robots.ravel(), rows.ravel()]).astype(np.float32)
