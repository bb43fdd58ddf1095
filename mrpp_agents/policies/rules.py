"""Rule baselines that need no learning: the bar every trained policy must clear.

=================  =========================================================================
name               policy
=================  =========================================================================
``greedy``         move in the direction nearest the goal bearing (score = cosine between
                   the move and the observed goal vector); stop once the goal is within
                   ``goal_tolerance``
``greedy-safe``    the same, skipping moves that would collide with what the robot's own
                   lidar sees (obstacles, walls and teammates: the swept-disc test of
                   :func:`mrpp_agents.policies.safety.lidar_clear_moves` with a 5 cm margin); when
                   every move is blocked it stops
=================  =========================================================================

Both read only the robot's own observation (``goal``, ``lidar``): no privileged map, no
communication. The scores order the actions (higher = better), so they also rank the
fallbacks of :class:`~mrpp_agents.policies.safety.SafeSequentialPolicy`:

* ``greedy``: ``cos(move, goal)`` in ``[-1, 1]`` for the 8 moves; stop scores ``-2``
  (last) unless the goal is within ``goal_tolerance`` (then ``+2``, first).
* ``greedy-safe``: the same, minus 10 for every blocked move; stop scores ``-5`` (below
  every clear move, above every blocked one) unless the goal is within tolerance.

Ties (a goal exactly between two directions) go to the lower action index, as everywhere
(:func:`mrpp_agents.policies.protocol.ranking`). The observed goal is the true relative goal inside
the field of view and its direction beyond it (:mod:`mrpp_env.observation`), so the
rules always know which way the goal lies.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from mrpp_agents.policies.clearance import lidar_clear_moves
from mrpp_agents.policies.protocol import N_ACTIONS, STOP_ACTION, Policy
from mrpp_env.config import EnvConfig
from mrpp_env.geometry import ACTION_DIRECTIONS

__all__ = ["RULES", "GreedyPolicy"]

RULES: tuple[str, ...] = ("greedy", "greedy-safe")

_STOP_LAST = -2.0
_STOP_AT_GOAL = 2.0
_BLOCKED_PENALTY = 10.0
_STOP_WHEN_BLOCKED = -5.0
LIDAR_MARGIN = 0.05
"""Clearance (metres, beyond the robot radius) that ``greedy-safe`` keeps from lidar hits."""


class GreedyPolicy(Policy):
    """``greedy`` (``safe=False``) or ``greedy-safe`` (``safe=True``); see the module docs.

    Args:
        config: the env's config (``goal_tolerance``, ``l_step``, ``robot_radius``,
            ``lidar_range``); default ``EnvConfig()``.
        safe: skip moves blocked by the robot's own lidar hits.
    """

    def __init__(self, config: EnvConfig | None = None, safe: bool = False) -> None:
        if config is not None and not isinstance(config, EnvConfig):
            raise ValueError(f"config must be an EnvConfig or None, got {config!r}")
        self.config = config or EnvConfig()
        self.safe = bool(safe)

    @property
    def name(self) -> str:
        return RULES[1] if self.safe else RULES[0]

    def __repr__(self) -> str:
        return f"GreedyPolicy({self.name})"

    def robot_scores(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """(9,) float64 scores of one robot from its observation."""
        goal = np.asarray(obs["goal"], dtype=np.float64)
        distance = float(np.hypot(*goal))
        scores = np.empty(N_ACTIONS, dtype=np.float64)
        scores[:STOP_ACTION] = ACTION_DIRECTIONS[:STOP_ACTION] @ (goal / max(distance, 1e-12))
        at_goal = distance <= self.config.goal_tolerance
        scores[STOP_ACTION] = _STOP_AT_GOAL if at_goal else _STOP_LAST
        if self.safe and not at_goal:
            clear = lidar_clear_moves(obs["lidar"], self.config, LIDAR_MARGIN)
            scores[:STOP_ACTION] -= _BLOCKED_PENALTY * ~clear[:STOP_ACTION]
            scores[STOP_ACTION] = _STOP_WHEN_BLOCKED
        return scores

    def scores(self, observations, graph, infos) -> dict[str, np.ndarray]:
        return {agent: self.robot_scores(obs) for agent, obs in observations.items()}
