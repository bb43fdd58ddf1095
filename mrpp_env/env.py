"""The MRPP PettingZoo environment: lidar disc robots navigating to individual goals.

.. code-block:: python

    import mrpp_env

    env = mrpp_env.parallel_env(map_type="complex", render_mode="rgb_array")
    observations, infos = env.reset(seed=0)
    while env.agents:
        actions = {a: infos[a]["expert_action"] for a in env.agents}
        observations, rewards, terminations, truncations, infos = env.step(actions)

The per-agent action check and the AEC form's class (:class:`MRPPAECEnv`, built by
:func:`env`) are :mod:`mrpp_env.aec`'s, re-exported here.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from mrpp_env import obstacle_memory
from mrpp_env.aec import MRPPAECEnv, check_action
from mrpp_env.config import STOP_ACTION, EnvConfig
from mrpp_env.geometry import ACTION_DIRECTIONS, obstacle_segments, wall_segments
from mrpp_env.global_state import global_state, state_space
from mrpp_env.graph import CommGraph, communication_graph
from mrpp_env.knowledge import KnowingExpert
from mrpp_env.layout_check import check_reset_options, world_from_options
from mrpp_env.observation import (
    ObservationBuilder,
    TeamObservation,
    observation_space,
    trail_positions,
)
from mrpp_env.physics import PhysicsWorld
from mrpp_env.planner import DistanceField, expert_actions
from mrpp_env.rewards import revisited, shaped_rewards
from mrpp_env.world import WorldLayout

RENDER_MODES: tuple[str, ...] = ("human", "rgb_array")
STATE_ROBOT_FIELDS: tuple[str, ...] = ("x", "y", "goal_x", "goal_y", "active")
STATE_OBSTACLE_FIELDS: tuple[str, ...] = ("cx", "cy", "length", "width", "cos", "sin")


class MRPPParallelEnv(ParallelEnv):
    """Multi-robot goal tracking among rectangular obstacles (MRPP-GeoGNN setting).

    ``N = config.n_robots`` disc robots (agents ``robot_0 … robot_{N-1}``) each drive to
    their own goal in a ``W × W`` arena of rotated rectangles. The world of each episode
    comes from :func:`mrpp_env.generate_world` (or is given with
    ``reset(options={"layout": layout})``).

    **Actions** — ``Discrete(9)`` per robot: ``0..7`` move ``l_step`` metres along angle
    ``n·pi/4`` counter-clockwise from +x (world frame), ``8`` stop. Every live agent must
    get an action every step (see *Bad input*). An action addressed to an agent that
    finished on an earlier step is *ignored, whatever its value*, with one
    ``UserWarning`` per env: wrappers that keep a fixed set of agents (torchrl's
    ``PettingZooWrapper(use_mask=True)``, SuperSuit's black death) send placeholders for
    them, PettingZoo's own ``aec_to_parallel`` drops such actions, and
    :class:`mrpp_env.MRPPTeamEnv` ignores finished robots' entries in the same way.

    **Observations** — the per-agent ``Dict`` of :mod:`mrpp_env.observation`
    (``local_map`` (C, d, d), ``lidar`` (R,), ``goal`` (2,), ``neighbor_mask`` (N,),
    ``neighbor_offset`` (N, 2)), float32, world-aligned, relative to the robot; ``C`` is
    3, plus one with ``trail_length > 0`` (the robot's own trail) and one with
    ``memory_scale > 0`` (its obstacle memory), both beyond the paper.

    **Dynamics** — pymunk contacts (:mod:`mrpp_env.physics`): unobstructed robots move
    exactly ``l_step``; blocked ones stop or slide; nothing penetrates by more than 1 cm
    or leaves the arena.

    **Episode end** — a robot whose centre comes within ``goal_tolerance`` of its goal is
    *terminated* and parks (its body stays as a static obstacle). After ``max_cycles``
    steps every remaining robot is *truncated*. Finished agents leave ``env.agents``.

    **Rewards** — :class:`mrpp_env.config.RewardConfig`: geodesic progress, goal bonus,
    collision and time penalties.

    **Infos** — for every agent that acted (and at reset): ``distance_to_goal`` (geodesic
    metres on the static map), ``path_length`` (metres travelled so far), ``collided``
    (bool, this step), ``reached`` (bool) and, when ``config.expert_labels`` (default),
    ``expert_action`` (int, the expert's action for the *current* state, i.e. the label
    of the observation returned alongside it).

    **Team graph** — :meth:`communication_graph` (from the true positions) or
    :func:`mrpp_env.graph_from_observations` (from the agents' observations).

    **State** — :meth:`state`: float32 vector of ``N × (x, y, goal_x, goal_y, active)``
    followed by ``M × (cx, cy, length, width, cos angle, sin angle)``.

    **Rendering** — ``render_mode="rgb_array"`` returns an (H, W, 3) uint8 frame with
    obstacles, robots, goals, communication edges, trajectories and the lidar of robot
    :attr:`lidar_robot`; ``"human"`` shows it in a matplotlib window.

    **Bad input** — ``step`` raises ``ValueError`` naming the agent and the value for a
    live agent's action that is not an integer (bools, floats, NaN included) or out of
    ``0..8``, for an action for an unknown agent, and for a live agent without an action;
    ``reset`` raises ``ValueError`` for ``options`` that are not a mapping (or None) and
    warns about (and ignores) a key it does not know (:data:`RESET_OPTIONS`). Nothing is
    clipped. Reading the state (:attr:`positions`, :meth:`state`, ...) before
    the first ``reset()`` raises ``RuntimeError``.

    **Layouts** — ``reset(options={"layout": layout})`` runs a given
    :class:`mrpp_env.WorldLayout`, refused with :class:`mrpp_env.LayoutError` (a
    ``ValueError`` naming the robot or obstacle) unless it is physically possible (see
    :func:`mrpp_env.validate_layout`); ``options={"layout": layout, "validate_layout":
    False}`` skips the placement checks for users who deliberately test such states
    (obstacle sizes and arena bounds are always checked).

    **Seeding** — :attr:`np_random` is the env's ``numpy.random.Generator``, the only
    source of randomness of world generation: ``reset(seed=s)`` replaces it with
    ``np.random.default_rng(s)``, ``reset()`` continues it (an unseeded env draws fresh
    OS entropy the first time it is needed). The same seed gives the same episode for
    the same actions. Wrappers may draw from it (SuperSuit's ``frame_skip_v0``, PettingZoo's
    ``FrameSkipParallelV1`` read ``env.unwrapped.np_random``); that advances the world
    sequence of later unseeded resets, as it does for Gymnasium envs.
    """

    metadata = {
        "name": "mrpp_v0",
        "render_modes": list(RENDER_MODES),
        "render_fps": 8,
        "is_parallelizable": True,
    }

    def __init__(
        self, config: EnvConfig | None = None, render_mode: str | None = None, **overrides: Any
    ) -> None:
        if config is not None and not isinstance(config, EnvConfig):
            raise ValueError(f"config must be an EnvConfig or None, got {config!r}")
        config = config or EnvConfig()
        self.config: EnvConfig = config.replace(**overrides) if overrides else config
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(
                f"render_mode must be one of {RENDER_MODES} or None, got {render_mode!r}"
            )
        self.render_mode = render_mode
        n = self.config.n_robots
        self.possible_agents = [f"robot_{i}" for i in range(n)]
        self.agents: list[str] = []
        self._agent_index = {a: i for i, a in enumerate(self.possible_agents)}
        self.observation_spaces = {a: observation_space(self.config) for a in self.possible_agents}
        self.action_spaces = {
            a: spaces.Discrete(self.config.n_actions) for a in self.possible_agents
        }
        self.state_space = state_space(self.config)
        self.lidar_robot: int = 0
        """Index of the robot whose lidar :meth:`render` draws."""
        self._np_random: np.random.Generator | None = None
        self._viewer = None
        self._warned_finished = False
        self.layout: WorldLayout | None = None
        self.num_steps: int = 0

    # ----------------------------------------------------------------- seeding
    @property
    def np_random(self) -> np.random.Generator:
        """The env's generator (see *Seeding*); created from OS entropy on first use."""
        if self._np_random is None:
            self._np_random = np.random.default_rng()
        return self._np_random

    @np_random.setter
    def np_random(self, value: np.random.Generator) -> None:
        if not isinstance(value, np.random.Generator):
            raise ValueError(f"np_random must be a numpy.random.Generator, got {value!r}")
        self._np_random = value

    # ----------------------------------------------------------------- spaces
    def observation_space(self, agent: str) -> spaces.Dict:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self.action_spaces[agent]

    # ------------------------------------------------------------------ reset
    def reset(
        self, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, dict[str, Any]]]:
        """Start an episode on a new world (or ``options["layout"]``).

        ``options``: None or a mapping with keys from :data:`RESET_OPTIONS`; anything else
        (a list, a string, a number) is a ``ValueError`` naming its type and value.
        """
        cfg = self.config
        options = check_reset_options(options)
        if seed is not None:
            self._np_random = np.random.default_rng(seed)
        layout, field = world_from_options(cfg, options, lambda: self.np_random)
        self.layout = layout
        self._field: DistanceField = field
        self._physics = PhysicsWorld(
            layout.obstacles,
            cfg.arena_size,
            cfg.robot_radius,
            layout.starts,
            cfg.physics_substeps,
            cfg.settle_substeps,
            cfg.physics_fast_path,
        )
        edges = obstacle_segments(layout.obstacles)
        self._observer = ObservationBuilder(
            cfg, np.concatenate([edges, wall_segments(cfg.arena_size)]), edges
        )
        n = cfg.n_robots
        self._positions = np.array(layout.starts, dtype=np.float64)
        self._goals = np.array(layout.goals, dtype=np.float64)
        self._active = np.ones(n, dtype=bool)
        self._reached = np.zeros(n, dtype=bool)
        self._path_length = np.zeros(n, dtype=np.float64)
        self._collided = np.zeros(n, dtype=bool)
        self._trajectories: list[list[np.ndarray]] = [[p.copy()] for p in self._positions]
        self._memory = obstacle_memory.empty(cfg) if cfg.memory_scale else None
        self.num_steps = 0
        self.agents = list(self.possible_agents)
        ids = np.arange(n)
        self._labels = np.full(n, -1, dtype=np.int64)
        self._distance = np.full(n, np.nan)
        self._knowing = KnowingExpert(cfg, layout)  # expert_knowledge's labels
        self._update_expert(ids)
        team = self._observer.build(
            self._positions, self._goals, self._active, None, self._trails(ids), self._memory
        )
        self._knowing.relabel(team, self._positions, self._active, self._labels)
        if self.render_mode == "human":
            self.render()
        return self._split(team), self._infos(ids)

    # ------------------------------------------------------------------- step
    def step(self, actions: Mapping[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Apply one action per live agent; see the class docstring for the contract."""
        if not self.agents:
            raise RuntimeError("step() called with no live agents: call reset() first")
        cfg = self.config
        chosen = self._validate_actions(actions)
        live = np.flatnonzero(self._active)
        displacement = np.zeros((cfg.n_robots, 2))
        displacement[live] = ACTION_DIRECTIONS[chosen[live]] * cfg.l_step
        before = self._positions
        self._positions, collided = self._physics.step(displacement)
        moved = np.hypot(*(self._positions - before).T)
        self._path_length[live] += moved[live]
        self._collided = collided & self._active
        for i in live:
            self._trajectories[i].append(self._positions[i].copy())
        self.num_steps += 1

        distance_before = self._distance[live]
        to_goal = np.hypot(*(self._positions[live] - self._goals[live]).T)
        reached_now = to_goal <= cfg.goal_tolerance
        for i in live[reached_now]:
            self._physics.park(int(i))
        self._reached[live[reached_now]] = True
        self._active[live[reached_now]] = False
        self._update_expert(live)

        revisits = None
        if cfg.reward.revisit > 0.0:
            window = cfg.reward.revisit_window
            revisits = [revisited(self._trajectories[i], cfg.l_step, window) for i in live]
        reward = shaped_rewards(
            cfg.reward,
            distance_before,
            self._distance[live],
            reached_now,
            self._collided[live],
            revisits,
        )
        truncate = self.num_steps >= cfg.max_cycles
        names = [self.possible_agents[i] for i in live]
        rewards = {a: float(r) for a, r in zip(names, reward)}
        terminations = {a: bool(t) for a, t in zip(names, reached_now)}
        truncations = {a: bool(truncate and not t) for a, t in zip(names, reached_now)}
        observer_mask = np.zeros(cfg.n_robots, dtype=bool)
        observer_mask[live] = True
        team = self._observer.build(
            self._positions,
            self._goals,
            self._active,
            observers=observer_mask,
            trails=self._trails(live),
            memory=self._memory,
        )
        self._knowing.relabel(team, self._positions, self._active, self._labels)
        observations = self._split(team)
        infos = self._infos(live)
        self.agents = [a for a in names if not (terminations[a] or truncations[a])]
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def _validate_actions(self, actions: Mapping[str, Any]) -> np.ndarray:
        if not isinstance(actions, Mapping):
            raise ValueError(f"actions must be a dict agent -> int, got {actions!r}")
        chosen = np.full(self.config.n_robots, STOP_ACTION, dtype=np.int64)
        n_actions = self.config.n_actions
        finished = []
        for agent, value in actions.items():
            index = self._agent_index.get(agent)
            if index is None:
                raise ValueError(
                    f"action for unknown agent {agent!r} (value {value!r}); "
                    f"agents are {self.possible_agents[0]}..{self.possible_agents[-1]}"
                )
            if not self._active[index]:
                finished.append(agent)  # ignored whatever its value (class docstring)
                continue
            chosen[index] = check_action(agent, value, n_actions)
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(
                f"missing action for live agent {missing[0]!r} (value None); every live "
                f"agent needs an action each step ({len(missing)} missing: {missing})"
            )
        if finished and not self._warned_finished:
            self._warned_finished = True
            warnings.warn(
                f"ignoring actions for agents that finished on an earlier step {finished}; "
                "later ones are ignored without this warning",
                stacklevel=3,
            )
        return chosen

    # ---------------------------------------------------------------- helpers
    def _update_expert(self, ids: np.ndarray) -> None:
        """Refresh the geodesic distance (and the expert label) of robots ``ids``."""
        if not len(ids):
            return
        pos = self._positions[ids]
        if self.config.expert_labels:
            self._labels[ids], self._distance[ids] = expert_actions(
                self._field, pos, ids, self.layout.obstacles, self.config
            )
        else:
            self._distance[ids] = self._field.distance(pos, ids)
        self._labels[ids[self._reached[ids]]] = STOP_ACTION

    def _trails(self, ids: np.ndarray) -> np.ndarray | None:
        """(K, T, 2) trails of robots ``ids`` (:mod:`mrpp_env.observation`), None when
        ``trail_length`` is 0 (nothing is computed then)."""
        length = self.config.trail_length
        return trail_positions(self._trajectories, ids, length) if length else None

    def _split(self, team: TeamObservation) -> dict[str, dict[str, np.ndarray]]:
        return {self.possible_agents[i]: team.agent(row) for row, i in enumerate(team.robot_ids)}

    def _infos(self, ids: np.ndarray) -> dict[str, dict[str, Any]]:
        infos = {}
        for i in ids:
            info: dict[str, Any] = {
                "distance_to_goal": float(self._distance[i]),
                "path_length": float(self._path_length[i]),
                "collided": bool(self._collided[i]),
                "reached": bool(self._reached[i]),
            }
            if self.config.expert_labels:
                info["expert_action"] = int(self._labels[i])
            infos[self.possible_agents[i]] = info
        return infos

    # ------------------------------------------------------------ team views
    def _require_reset(self, what: str) -> None:
        if self.layout is None:
            raise RuntimeError(f"{what} is only defined after reset(): call env.reset() first")

    def communication_graph(self) -> CommGraph:
        """The communication graph of the live robots (see :mod:`mrpp_env.graph`)."""
        self._require_reset("communication_graph()")
        return communication_graph(
            self._positions, self._active, self.config.r_com, self.possible_agents
        )

    @property
    def positions(self) -> np.ndarray:
        """(N, 2) float64 robot centres in metres (a copy)."""
        self._require_reset("positions")
        return self._positions.copy()

    @property
    def goals(self) -> np.ndarray:
        """(N, 2) float64 goals in metres (a copy)."""
        self._require_reset("goals")
        return self._goals.copy()

    @property
    def reached(self) -> np.ndarray:
        """(N,) bool robots that reached their goal (a copy)."""
        self._require_reset("reached")
        return self._reached.copy()

    @property
    def trails(self) -> np.ndarray:
        """(N, T, 2) float64 each robot's positions at the start of its last ``T =
        trail_length`` steps, column ``k-1`` the one ``k`` steps ago, NaN where it has
        fewer (what map channel 3 draws; (N, 0, 2) when ``trail_length`` is 0)."""
        self._require_reset("trails")
        n, length = self.config.n_robots, self.config.trail_length
        return trail_positions(self._trajectories, np.arange(n), length)

    @property
    def memory(self) -> np.ndarray:
        """(N, G, G) bool each robot's obstacle memory (:mod:`mrpp_env.obstacle_memory`;
        what the memory channel draws), a copy; (N, 0, 0) when ``memory_scale`` is 0."""
        self._require_reset("memory")
        if self._memory is None:
            return np.zeros((self.config.n_robots, 0, 0), dtype=np.bool_)
        return self._memory.copy()

    @property
    def distance_field(self) -> DistanceField:
        """The expert's distance-to-goal field of the current world."""
        self._require_reset("distance_field")
        return self._field

    def state(self) -> np.ndarray:
        """Global state for centralised critics, float32 (see the class docstring)."""
        self._require_reset("state()")
        return global_state(self._positions, self._goals, self._active, self.layout.obstacles)

    # ------------------------------------------------------------- rendering
    def render(self) -> np.ndarray | None:
        """Draw the current state (see the class docstring); ``None`` in human mode."""
        if self.render_mode is None:
            warnings.warn("render() called without a render_mode", stacklevel=2)
            return None
        from mrpp_env.frames import HumanViewer
        from mrpp_env.render import render_frame

        frame = render_frame(self.render_scene())
        if self.render_mode == "rgb_array":
            return frame
        if self._viewer is None:
            self._viewer = HumanViewer()
        self._viewer.show(frame)
        return None

    def render_scene(self):
        """The :class:`mrpp_env.render.RenderScene` of the current state."""
        from mrpp_env.render import RenderScene

        self._require_reset("render_scene()")
        graph = self.communication_graph()
        lidar_robot = self.lidar_robot if self._active[self.lidar_robot] else None
        ranges = None
        if lidar_robot is not None:
            ranges = self._observer.lidar(self._positions, lidar_robot)
        return RenderScene(
            arena_size=self.config.arena_size,
            obstacles=self.layout.obstacles,
            robot_radius=self.config.robot_radius,
            positions=self._positions.copy(),
            goals=self._goals.copy(),
            active=self._active.copy(),
            reached=self._reached.copy(),
            edges=graph.node_ids[graph.edge_index],
            lidar_robot=lidar_robot,
            lidar_ranges=ranges,
            trajectories=[np.array(t) for t in self._trajectories],
            step=self.num_steps,
        )

    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None


def parallel_env(
    config: EnvConfig | None = None, render_mode: str | None = None, **overrides: Any
) -> MRPPParallelEnv:
    """The ``ParallelEnv``; keyword ``overrides`` are :class:`EnvConfig` fields."""
    return MRPPParallelEnv(config, render_mode=render_mode, **overrides)


def env(
    config: EnvConfig | None = None, render_mode: str | None = None, **overrides: Any
) -> OrderEnforcingWrapper:
    """The AEC form: :class:`MRPPAECEnv` of :func:`parallel_env`, order-enforced as
    PettingZoo's ``parallel_to_aec`` does."""
    return OrderEnforcingWrapper(
        MRPPAECEnv(parallel_env(config, render_mode=render_mode, **overrides))
    )
