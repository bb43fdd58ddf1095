"""A single-agent Gymnasium view of the whole team, for single-agent RL libraries.

Stable-baselines3 and most single-agent libraries want one ``Box``/``Dict`` observation,
one action space and one scalar reward per step, with every field of a fixed shape.
:class:`MRPPTeamEnv` wraps :class:`mrpp_env.MRPPParallelEnv` so that the *team* is the
agent:

===================  ===============  ==========================================================
observation key      shape            meaning
===================  ===============  ==========================================================
``local_map``        (N, C, d, d)     row ``i``: robot ``i``'s local map (zeros once finished;
                                      ``C = config.map_channels``)
``lidar``            (N, R)           metres
``goal``             (N, 2)           metres, relative to the robot
``neighbor_mask``    (N, N)           row ``i`` = robot ``i``'s ``neighbor_mask``
``neighbor_offset``  (N, N, 2)        row ``i`` = robot ``i``'s ``neighbor_offset``, metres
``active``           (N,)             1.0 while robot ``i`` still drives (has not reached)
===================  ===============  ==========================================================

Rows ``i`` are exactly the env's per-agent observation of ``robot_i`` (same values,
float32). A robot that has reached its goal keeps the zero row it gets from then on and
``active = 0``: it *stays* finished. In the observation returned by the step that ends an
episode by truncation, the truncated robots keep ``active = 1`` (they did not reach), so a
critic can bootstrap from them.

**Action** — ``MultiDiscrete([9] * N)``; entry ``i`` is robot ``i``'s action. Entries of
finished robots are ignored, whatever their value (the underlying env treats actions for
finished agents the same way), so a policy may output anything there.

**Reward** — the team reward: the sum (``team_reward="sum"``, the default) or the mean
over the robots that were live during the step of their per-robot rewards
(:class:`mrpp_env.RewardConfig`).

**Episode end** — ``terminated`` when every robot has reached its goal; ``truncated``
when ``max_cycles`` steps have passed with some robot still driving.

**Info** — ``reached`` (robots at their goal, int), ``collisions`` (robots whose move a
contact disturbed this step, int), ``expert_action`` ((N,) int64, -1 for finished
robots; only with ``expert_labels``), ``path_length`` ((N,) float64, metres each robot
has travelled this episode; the safe execution's odometry reads it); after a step also ``robot_rewards`` ((N,) float64,
each robot's own reward, 0 for robots that did not act) and ``robot_acted`` ((N,) bool,
the robots that were live during the step), for per-robot credit assignment; on the
last step ``is_success`` (all robots reached; stable-baselines3 logs its mean) and
``success_rate`` (fraction reached).

**Seeding** — ``reset(seed=s)`` seeds the wrapped env (so the same seed gives the same
world as ``parallel_env().reset(seed=s)``); ``reset(options={"layout": layout})`` replays
a world.

Choice: this view keeps the whole team in one sample (parameter sharing happens inside
the policy, which applies one network to every row; see :mod:`mrpp_agents.rl`), rather
than one sample per robot: a GNN needs its neighbours' features in the same forward
pass, and a per-robot sample holding the team would store the team ``N`` times.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mrpp_env.config import EnvConfig
from mrpp_env.env import MRPPParallelEnv
from mrpp_env.observation import OBSERVATION_KEYS, observation_space

TEAM_REWARDS: tuple[str, ...] = ("sum", "mean")
PER_ROBOT_KEYS: tuple[str, ...] = OBSERVATION_KEYS
"""The per-robot keys of the team observation: exactly the env's observation keys."""


def team_observation_space(config: EnvConfig) -> spaces.Dict:
    """The :class:`MRPPTeamEnv` observation space (see the module table)."""
    per_agent = observation_space(config)
    n = config.n_robots
    fields = {}
    for key in PER_ROBOT_KEYS:
        box = per_agent[key]
        low = np.broadcast_to(box.low, (n, *box.shape)).astype(np.float32)
        high = np.broadcast_to(box.high, (n, *box.shape)).astype(np.float32)
        fields[key] = spaces.Box(low, high, dtype=np.float32)
    fields["active"] = spaces.Box(0.0, 1.0, shape=(n,), dtype=np.float32)
    return spaces.Dict(fields)


class MRPPTeamEnv(gym.Env):
    """The team as one Gymnasium agent (see the module docstring).

    Args:
        config: the env's :class:`EnvConfig` (default ``EnvConfig()``).
        team_reward: ``"sum"`` or ``"mean"`` of the per-robot rewards.
        render_mode: passed to the wrapped env (``"rgb_array"`` or ``"human"``).
        **overrides: :class:`EnvConfig` fields.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 8}

    def __init__(
        self,
        config: EnvConfig | None = None,
        team_reward: str = "sum",
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        if team_reward not in TEAM_REWARDS:
            raise ValueError(f"team_reward must be one of {TEAM_REWARDS}, got {team_reward!r}")
        self.parallel_env = MRPPParallelEnv(config, render_mode=render_mode, **overrides)
        self.config: EnvConfig = self.parallel_env.config
        self.team_reward = team_reward
        self.render_mode = render_mode
        n = self.config.n_robots
        self.observation_space = team_observation_space(self.config)
        self.action_space = spaces.MultiDiscrete(np.full(n, self.config.n_actions))
        self._index = {a: i for i, a in enumerate(self.parallel_env.possible_agents)}
        self._obs: dict[str, np.ndarray] | None = None

    # ------------------------------------------------------------------ api
    def reset(
        self, *, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        observations, infos = self.parallel_env.reset(seed=seed, options=options)
        self._obs = {
            key: np.zeros(space.shape, dtype=np.float32)
            for key, space in self.observation_space.spaces.items()
        }
        self._obs["active"][:] = 1.0
        self._write_rows(observations)
        info = self._team_info(infos, done=False)
        info["path_length"] = self._path_lengths(infos)
        return self._copy(), info

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        if self._obs is None or not self.parallel_env.agents:
            raise RuntimeError("step() needs reset() first (the episode is over)")
        action = np.asarray(action)
        n = self.config.n_robots
        if action.shape != (n,):
            raise ValueError(f"action must have shape ({n},) (one per robot), got {action.shape}")
        if not np.issubdtype(action.dtype, np.integer):
            raise ValueError(f"action must hold integers, got dtype {action.dtype}: {action}")
        actions = {a: action[self._index[a]] for a in self.parallel_env.agents}
        observations, rewards, terminations, truncations, infos = self.parallel_env.step(actions)
        for agent, reached in terminations.items():
            if reached:
                i = self._index[agent]
                self._obs["active"][i] = 0.0
                observations.pop(agent, None)
                for key in PER_ROBOT_KEYS:
                    self._obs[key][i] = 0.0
        self._write_rows(observations)
        values = np.fromiter(rewards.values(), dtype=np.float64, count=len(rewards))
        reward = float(values.sum() if self.team_reward == "sum" else values.mean())
        done = not self.parallel_env.agents
        terminated = done and bool(self.parallel_env.reached.all())
        truncated = done and not terminated
        info = self._team_info(infos, done)
        info["robot_rewards"] = np.zeros(self.config.n_robots, dtype=np.float64)
        info["robot_acted"] = np.zeros(self.config.n_robots, dtype=bool)
        for agent, value in rewards.items():
            info["robot_rewards"][self._index[agent]] = value
            info["robot_acted"][self._index[agent]] = True
        info["path_length"] = self._path_lengths(infos)
        return self._copy(), reward, terminated, truncated, info

    def render(self):
        return self.parallel_env.render()

    def close(self) -> None:
        self.parallel_env.close()

    # ---------------------------------------------------------------- helpers
    def _write_rows(self, observations: Mapping[str, Mapping[str, np.ndarray]]) -> None:
        for agent, obs in observations.items():
            i = self._index[agent]
            for key in PER_ROBOT_KEYS:
                self._obs[key][i] = obs[key]

    def _path_lengths(self, infos: Mapping[str, Mapping[str, Any]]) -> np.ndarray:
        """(N,) metres each robot has travelled this episode (0 for robots not in
        ``infos``)."""
        out = np.zeros(self.config.n_robots, dtype=np.float64)
        for agent, agent_info in infos.items():
            out[self._index[agent]] = agent_info.get("path_length", 0.0)
        return out

    def _copy(self) -> dict[str, np.ndarray]:
        return {key: value.copy() for key, value in self._obs.items()}

    def _team_info(self, infos: Mapping[str, Mapping[str, Any]], done: bool) -> dict[str, Any]:
        reached = self.parallel_env.reached
        info: dict[str, Any] = {
            "reached": int(reached.sum()),
            "collisions": int(sum(bool(i.get("collided", False)) for i in infos.values())),
        }
        if self.config.expert_labels:
            labels = np.full(self.config.n_robots, -1, dtype=np.int64)
            for agent, agent_info in infos.items():
                if not agent_info["reached"]:
                    labels[self._index[agent]] = agent_info["expert_action"]
            info["expert_action"] = labels
        if done:
            info["is_success"] = bool(reached.all())
            info["success_rate"] = float(reached.mean())
        return info
