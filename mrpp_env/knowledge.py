"""What a robot knows of the obstacles, and the expert that knows only that.

The expert of :mod:`mrpp_env.planner` plans on the global map. A policy sees its own
lidar and local map; the *knowing expert* plans with only the obstacles the robot knows
(``EnvConfig.expert_knowledge``, beyond the paper, a diagnostic):

================  ====================================================================
knowledge         obstacles the planner knows
================  ====================================================================
``full``          every obstacle of the world (the paper's expert, the default)
``own``           those the robot's lidar hits *now* (a memoryless own view)
``own-memory``    those its lidar has hit at any step of the episode so far (a perfect
                  map memory of the robot's own view)
``1-hop``         those its own lidar and its communication neighbours' lidars hit now
                  (one hop of shared current views)
``1-hop-memory``  those its own and its neighbours' lidars have hit at any step so far
                  (each step's shared views remembered; memories are not forwarded)
================  ====================================================================

Played in closed loop, ``own`` measures what a memoryless policy with a perfect
imitation of the expert on its own view could reach, ``own-memory`` what a map
memory would add, and the ``1-hop`` forms what one hop of communication would add:
what the information allows, not what a network learns. The choices of
:mod:`mrpp_env.datasets.ceiling` hold (the same functions): an obstacle is known
**whole** once any ray hits it; the arena walls are always known; teammates are not
obstacles to the expert. The goal is the true goal (the knowing
expert knows where its goal is, as the ``goal_observation="exact"`` observation says).
"""

from __future__ import annotations

import numpy as np

from mrpp_env.config import EXPERT_KNOWLEDGE, EnvConfig
from mrpp_env.geometry import point_rectangle_distance
from mrpp_env.planner import build_distance_field, expert_decisions
from mrpp_env.world import WorldLayout

__all__ = [
    "EXPERT_KNOWLEDGE",
    "HIT_TOLERANCE",
    "knowing_expert_action",
    "obstacles_hit",
    "KnowingExpert",
]

HIT_TOLERANCE = 1e-3
"""Metres between a lidar end point and the obstacle outline it hit."""


def obstacles_hit(
    position: np.ndarray, ranges: np.ndarray, obstacles: np.ndarray, config: EnvConfig
) -> np.ndarray:
    """(M,) bool: the obstacles hit by a lidar scan.

    Args:
        position: (2,) the robot's position in metres.
        ranges: (R,) its lidar ranges in metres (ray ``k`` at angle ``2πk/R``; a ray at
            ``lidar_range`` hit nothing).
        obstacles: (M, 5) obstacle rows of the world.
        config: uses ``lidar_range`` and ``lidar_rays``.
    """
    ranges = np.asarray(ranges, dtype=np.float64)
    hit = ranges < config.lidar_range * (1.0 - 1e-6)
    seen = np.zeros(len(obstacles), dtype=bool)
    if not hit.any() or not len(seen):
        return seen
    angles = np.flatnonzero(hit) * (2.0 * np.pi / config.lidar_rays)
    points = np.asarray(position, dtype=np.float64) + ranges[hit, None] * np.stack(
        [np.cos(angles), np.sin(angles)], axis=1
    )
    gap = np.abs(point_rectangle_distance(points, obstacles))  # (P, M)
    seen[(gap < HIT_TOLERANCE).any(axis=0)] = True
    return seen


def knowing_expert_action(
    position: np.ndarray, target: np.ndarray, obstacles: np.ndarray, config: EnvConfig
) -> int:
    """The expert's action at ``position`` (2,) toward ``target`` (2,) when the planner
    knows only ``obstacles`` ((K, 5) rows; the arena walls are always known): the
    geodesic over them, moves checked against them only."""
    obstacles = np.asarray(obstacles, dtype=np.float64).reshape(-1, 5)
    field = build_distance_field(config, obstacles, np.asarray(target, dtype=np.float64)[None])
    actions, _, _ = expert_decisions(
        field, np.asarray(position)[None], np.zeros(1, np.int64), obstacles, config
    )
    return int(actions[0])


class KnowingExpert:
    """The env's labels under ``config.expert_knowledge`` other than "full", for one
    episode on ``layout`` (create one at every reset): :meth:`relabel` after each
    observation. With "full" (or without ``expert_labels``) it does nothing.

    Attributes:
        known: (N, M) bool, with a "-memory" knowledge every obstacle each robot has
            known this episode so far (all False at reset).
    """

    def __init__(self, config: EnvConfig, layout: WorldLayout) -> None:
        self.config, self.layout = config, layout
        self.known = np.zeros((len(layout.starts), len(layout.obstacles)), dtype=bool)
        self.active = config.expert_knowledge != "full" and config.expert_labels

    def relabel(self, team, positions: np.ndarray, live: np.ndarray, labels: np.ndarray) -> None:
        """Replace the label of every observed live robot by the knowing expert's.

        Args:
            team: the :class:`~mrpp_env.observation.TeamObservation` just built (its
                ``robot_ids`` rows, their ``lidar`` and ``neighbor_mask``): the state
                the labels are for.
            positions: (N, 2) robot positions in metres.
            live: (N,) bool robots still driving (one that reached its goal keeps its
                stop label).
            labels: (N,) int64 expert labels, updated in place.
        """
        if not self.active:
            return
        obstacles, config = self.layout.obstacles, self.config
        knowledge = config.expert_knowledge
        rows = [r for r, i in enumerate(team.robot_ids) if live[i]]
        hits = {
            r: obstacles_hit(positions[team.robot_ids[r]], team.lidar[r], obstacles, config)
            for r in rows
        }
        row_of = {int(team.robot_ids[r]): r for r in rows}
        for row in rows:
            i = team.robot_ids[row]
            hit = hits[row]
            if knowledge.startswith("1-hop"):  # neighbours are live robots: all observed
                for j in np.flatnonzero(team.neighbor_mask[row]):
                    hit = hit | hits[row_of[int(j)]]
            if knowledge.endswith("memory"):
                self.known[i] |= hit
                hit = self.known[i]
            target = self.layout.goals[i]
            labels[i] = knowing_expert_action(positions[i], target, obstacles[hit], config)
