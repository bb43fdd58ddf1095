"""Training inside the safe execution: PPO samples what :class:`SafeSequentialPolicy` runs.

Evaluation (``mrpp evaluate``, the fine-tuning validation) executes every policy inside
:class:`~mrpp_agents.policies.safety.SafeSequentialPolicy`: each robot, in index order, takes the
highest-ranked action that passes the static, dynamic and loop rules. Plain PPO rollouts
execute the raw sampled action instead, so the policy is trained on a system that is
not the one deployed (collisions the shield would have prevented are punished, moves it
would have replaced are credited).

:class:`TeamShield` closes that gap without breaking PPO's likelihood ratio. For every
live robot it hands the shield the scores ``logits + g`` with ``g`` i.i.d. standard
Gumbel noise. The shield's choice, the highest-scoring action among those that pass
every rule (``allowed``), is then by the Gumbel-max trick an exact sample of the
categorical restricted to ``allowed``::

    a_i ~ softmax(logits_i masked to allowed_i)

so the executed action *is* the sampled action, and its log-probability is that of the
masked categorical. :class:`~mrpp_agents.rl.robot_ppo.RobotPPO` stores ``allowed`` with
the rollout and recomputes the same masked distribution in every update. The
deterministic policy (argmax of the logits, shielded) is exactly what evaluation runs.
``allowed`` of a robot depends on the actions of the higher-priority robots chosen in
the same step (rule 2); it is fixed data for the update, like the observation.

The shield's rules and margins are :class:`SafeSequentialPolicy`'s defaults, the ones
evaluation uses; its odometry reads the team env's ``info["path_length"]``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor

from mrpp_agents.policies.protocol import FunctionPolicy
from mrpp_agents.policies.safety import RULES, SafeSequentialPolicy
from mrpp_env.config import STOP_ACTION, EnvConfig
from mrpp_env.observation import OBSERVATION_KEYS


def _no_scores(_obs: Mapping[str, np.ndarray]) -> np.ndarray:
    raise RuntimeError("TeamShield passes its own scores to SafeSequentialPolicy.choose")


def gumbel_like(logits: Tensor) -> Tensor:
    """Standard Gumbel noise of ``logits``' shape, from torch's global generator (seeded
    by SB3, so a run is reproducible)."""
    u = torch.rand(logits.shape, dtype=torch.float64).clamp_(1e-12, 1.0 - 1e-12)
    return -torch.log(-torch.log(u))


def masked_logits(logits: Tensor, allowed: Tensor) -> Tensor:
    """``logits`` with the actions not ``allowed`` (same shape, bool) at the dtype's
    minimum, i.e. probability 0 in a categorical."""
    return logits.masked_fill(~allowed, torch.finfo(logits.dtype).min)


class TeamShield:
    """One :class:`SafeSequentialPolicy` per team env of a vectorised rollout.

    Args:
        config: the training env's config (robot radius, step length, lidar range).
        n_envs: number of team envs.

    Call :meth:`sample` before each ``env.step`` and :meth:`observe` after it.
    :attr:`stats` sums the rules' interventions over every decision since the last
    :meth:`pop_stats`.
    """

    def __init__(self, config: EnvConfig, n_envs: int) -> None:
        self.config = config
        self.n_robots = config.n_robots
        self.agents = [f"robot_{i}" for i in range(self.n_robots)]
        self._index = {a: i for i, a in enumerate(self.agents)}
        none = FunctionPolicy(_no_scores, name="shielded PPO sample")
        self._shields = [SafeSequentialPolicy(none, config) for _ in range(n_envs)]
        self._path = np.zeros((n_envs, self.n_robots))

    def sample(
        self, obs: Mapping[str, np.ndarray], logits: np.ndarray, noise: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Shielded actions of every team.

        Args:
            obs: the team observations, arrays of shape (n_envs, N, ...) with ``active``.
            logits: (n_envs, N, 9) per-robot logits.
            noise: (n_envs, N, 9) Gumbel noise (:func:`gumbel_like`).

        Returns:
            ``(actions, allowed)``: (n_envs, N) int64 executed actions (STOP for finished
            robots) and (n_envs, N, 9) bool masks (all True for finished robots).
        """
        n_envs = len(self._shields)
        actions = np.full((n_envs, self.n_robots), STOP_ACTION, dtype=np.int64)
        allowed = np.ones((n_envs, self.n_robots, logits.shape[-1]), dtype=bool)
        scores = np.asarray(logits, dtype=np.float64) + np.asarray(noise, dtype=np.float64)
        for k, shield in enumerate(self._shields):
            live = np.flatnonzero(np.asarray(obs["active"][k]) > 0.5)
            observations = {
                self.agents[i]: {key: np.asarray(obs[key][k, i]) for key in OBSERVATION_KEYS}
                for i in live
            }
            infos = {self.agents[i]: {"path_length": float(self._path[k, i])} for i in live}
            team_scores = {self.agents[i]: scores[k, i] for i in live}
            for agent, (action, ok) in shield.choose(
                observations, infos, team_scores, self._index
            ).items():
                actions[k, self._index[agent]] = action
                allowed[k, self._index[agent]] = ok
        return actions, allowed

    def observe(self, infos: Sequence[Mapping[str, Any]], dones: np.ndarray) -> None:
        """After ``env.step``: keep each robot's ``path_length`` for the odometry and start
        the shield of every team whose episode ended afresh."""
        for k, (info, done) in enumerate(zip(infos, dones)):
            if done:
                self._shields[k].reset()
                self._path[k] = 0.0
            else:
                self._path[k] = info.get("path_length", 0.0)

    def pop_stats(self) -> dict[str, float]:
        """``{rule: interventions per decision}`` since the last call (then zeroed), and
        ``decisions``."""
        decisions = sum(s.stats["decisions"] for s in self._shields)
        out = {"decisions": float(decisions)}
        for rule in RULES:
            count = sum(s.stats[rule] for s in self._shields)
            out[rule] = count / decisions if decisions else 0.0
        for s in self._shields:
            s.reset_stats()
        return out
