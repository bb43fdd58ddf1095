"""The distance-field protocol and the planner factory."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from mrpp_env.config import EnvConfig
from mrpp_env.planner.grid import GridPlanner
from mrpp_env.planner.visibility import VisibilityGraphPlanner


@runtime_checkable
class DistanceField(Protocol):
    """Geodesic distance to each goal of one map (the expert's oracle).

    Attributes:
        goals: (G, 2) float64 goal positions in metres.
    """

    goals: np.ndarray

    def distance(self, points: np.ndarray, goal_ids: np.ndarray) -> np.ndarray:
        """Geodesic distance on the static map.

        Args:
            points: (K, 2) positions in metres.
            goal_ids: (K,) int indices into ``goals``.

        Returns:
            (K,) float64 distances in metres; ``inf`` where the goal is unreachable.
        """
        ...


def build_distance_field(
    config: EnvConfig, obstacles: np.ndarray, goals: np.ndarray
) -> DistanceField:
    """The distance field of one map, chosen by ``config.planner``.

    Args:
        config: uses ``planner``, ``arena_size``, ``robot_radius``, ``planner_margin``
            (inflation = radius + margin) and ``grid_resolution``.
        obstacles: (M, 5) obstacle rows.
        goals: (G, 2) goal positions in metres.

    Returns:
        A :class:`VisibilityGraphPlanner` ("visibility") or :class:`GridPlanner` ("grid").
    """
    inflation = config.robot_radius + config.planner_margin
    if config.planner == "visibility":
        return VisibilityGraphPlanner.build(obstacles, goals, config.arena_size, inflation)
    if config.planner == "grid":
        return GridPlanner.build(
            obstacles, goals, config.arena_size, inflation, config.grid_resolution
        )
    raise ValueError(
        f"EnvConfig.planner must be one of ('visibility', 'grid'), got {config.planner!r}"
    )
