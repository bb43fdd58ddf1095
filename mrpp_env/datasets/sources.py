"""Where the team states of a data set come from, and the record of one stored state.

* :func:`world_snapshots` — one world's obstacles and its snapshot records, for either
  :data:`SOURCES` entry: ``"snapshot"`` (fresh placements, the team at its starts) or
  ``"rollout"`` (states sampled from an expert episode); the choices are documented in
  :mod:`mrpp_env.datasets.generate` ("Worlds and snapshots", "Sample").
* :func:`policy_rollout` / :class:`RolloutState` — every state of one episode of any
  team policy, with the env's expert labels (the rollout source; ``mrpp_agents.dagger``
  collects its policies' states with it).
* :func:`team_record`, :func:`rollout_record`, :func:`snapshot_builder` — the arrays of
  one stored state and the sensor model that senses them as the env does.

The shard files and the manifest these records go into: :mod:`mrpp_env.datasets.writer`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from mrpp_env import obstacle_memory
from mrpp_env.config import EnvConfig
from mrpp_env.env import MRPPParallelEnv
from mrpp_env.errors import WorldGenerationError
from mrpp_env.geometry import obstacle_segments, wall_segments
from mrpp_env.observation import ObservationBuilder
from mrpp_env.planner import expert_decisions
from mrpp_env.world import generate_placement, generate_world_with_field

SOURCES: tuple[str, ...] = ("snapshot", "rollout")
"""Where a data set's snapshots come from (:mod:`mrpp_env.datasets.generate`)."""


def rollout_record(
    config: EnvConfig,
    builder: ObservationBuilder,
    layout: Any,
    field: Any,
    state: Any,
    step: int,
) -> dict[str, np.ndarray]:
    """:func:`team_record` of one state of :func:`policy_rollout` in world ``layout``
    (its expert ``field``), with the expert's 9 action costs of every robot."""
    _, _, costs = expert_decisions(
        field, state.positions, np.arange(config.n_robots), layout.obstacles, config
    )
    return team_record(config, builder, layout.starts, state.positions, layout.goals,
                       state.active, state.labels, state.distance, costs, step,
                       state.trails, state.memory)  # fmt: skip


def team_record(
    config: EnvConfig,
    builder: ObservationBuilder,
    starts: np.ndarray,
    positions: np.ndarray,
    goals: np.ndarray,
    active: np.ndarray,
    labels: np.ndarray,
    distance: np.ndarray,
    costs: np.ndarray,
    step: int,
    trails: np.ndarray | None = None,
    memory: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """The arrays of one stored team state (the module's "Sample"), N robots.

    Args:
        config: the data set's env config.
        builder: :func:`snapshot_builder` of the world (senses lidar and line of sight).
        starts, positions, goals: (N, 2) metres.
        active: (N,) bool live robots.
        labels: (N,) expert actions; distance: (N,) metres; costs: (N, 9) metres.
        step: env step of the state.
        trails: (N, T, 2) metres, each robot's own trail (:attr:`MRPPParallelEnv.trails`,
            NaN where none; default: none, a team at its starts). Stored as ``"trail"``
            only when ``config.trail_length = T > 0``, so other records are unchanged.
        memory: (N, G, G) bool each robot's obstacle memory with this state's scan
            (:attr:`MRPPParallelEnv.memory`; default: a team at its starts, whose memory
            is the scan of this state, as at ``reset``). Stored bit-packed as
            ``"memory"`` (N, ceil(G²/8)) uint8 only when ``config.memory_scale > 0``.

    Rows of inactive robots hold zeros / -1 / nan (and an empty memory).
    """
    n, rays = config.n_robots, config.lidar_rays
    ids = np.flatnonzero(active)
    lidar = np.zeros((n, rays), dtype=np.float32)
    visible = np.zeros((n, n), dtype=bool)
    lidar[ids], visible[ids] = builder.sense(positions, active, ids)
    return (
        {
            "starts": np.asarray(starts, dtype=np.float64),
            "positions": np.asarray(positions, dtype=np.float64),
            "goals": np.asarray(goals, dtype=np.float64),
            "active": np.asarray(active, dtype=bool),
            "lidar": lidar,
            "visible": visible,
            "labels": np.where(active, labels, -1).astype(np.int8),
            "distance": np.where(active, distance, np.nan).astype(np.float32),
            "costs": np.where(active[:, None], costs, np.nan).astype(np.float32),
            "step": np.int32(step),
        }
        | _trail_record(config, active, trails)
        | _memory_record(config, ids, positions, lidar, memory)
    )


def _trail_record(config: EnvConfig, active: np.ndarray, trails: np.ndarray | None) -> dict:
    """``{"trail": (N, T, 2) float64}`` (NaN rows for inactive robots), or ``{}`` when
    ``trail_length`` is 0."""
    n, length = config.n_robots, config.trail_length
    if not length:
        return {}
    if trails is None:
        return {"trail": np.full((n, length, 2), np.nan)}
    trails = np.asarray(trails, dtype=np.float64)
    if trails.shape != (n, length, 2):
        raise ValueError(
            f"trails must have shape (n_robots, trail_length, 2) = ({n}, {length}, 2), "
            f"got {trails.shape}"
        )
    return {"trail": np.where(np.asarray(active, dtype=bool)[:, None, None], trails, np.nan)}


def _memory_record(
    config: EnvConfig,
    ids: np.ndarray,
    positions: np.ndarray,
    lidar: np.ndarray,
    memory: np.ndarray | None,
) -> dict:
    """``{"memory": (N, B) uint8}`` (the live robots' rows, the others empty), or ``{}``
    when ``memory_scale`` is 0; ``memory`` None: the memory of this scan alone."""
    if not config.memory_scale:
        return {}
    kept = obstacle_memory.empty(config)
    if memory is None:
        obstacle_memory.remember(kept, config, positions, ids, lidar[ids])
    else:
        memory = np.asarray(memory, dtype=np.bool_)
        if memory.shape != kept.shape:
            raise ValueError(
                f"memory must have shape (n_robots, G, G) = {kept.shape} (G = "
                f"EnvConfig.memory_grid_size), got {memory.shape}"
            )
        kept[ids] = memory[ids]
    return {"memory": obstacle_memory.pack(kept)}


def world_snapshots(
    config: EnvConfig, source: str, count: int, rng: np.random.Generator
) -> tuple[np.ndarray, list[dict[str, np.ndarray]]]:
    """The obstacles of one world and ``count`` snapshot records drawn from ``rng``.

    A world on which a later snapshot's placement cannot be made (every goal reachable
    from its start, :func:`mrpp_env.world.generate_placement`) is dropped and a new
    world is drawn from the same ``rng`` (deterministic; walled-in regions make this
    happen in cluttered families such as ``walls-*``), at most ``max_world_attempts``
    times."""
    for attempt in range(config.max_world_attempts):
        layout, field = generate_world_with_field(config, rng)
        try:
            return _world_records(config, source, count, rng, layout, field)
        except WorldGenerationError:
            if attempt + 1 == config.max_world_attempts:
                raise
    raise AssertionError("unreachable")


def snapshot_builder(config: EnvConfig, obstacles: np.ndarray) -> ObservationBuilder:
    """The sensor model of a world with ``obstacles`` (M, 5), as the env builds it (so a
    stored lidar re-assembles bit-exactly into the env's observations)."""
    edges = obstacle_segments(obstacles)
    return ObservationBuilder(
        config, np.concatenate([edges, wall_segments(config.arena_size)]), edges
    )


def _world_records(config, source, count, rng, layout, field):
    builder = snapshot_builder(config, layout.obstacles)
    n = config.n_robots
    everyone = np.ones(n, dtype=bool)
    records = []
    if source == "snapshot":
        for k in range(count):
            if k:
                layout, field = generate_placement(config, layout.obstacles, rng)
            labels, distance, costs = expert_decisions(
                field, layout.starts, np.arange(n), layout.obstacles, config
            )
            records.append(
                team_record(
                    config,
                    builder,
                    layout.starts,
                    layout.starts,
                    layout.goals,
                    everyone,
                    labels,
                    distance,
                    costs,
                    0,
                )
            )
        return layout.obstacles, records
    if source != "rollout":
        raise ValueError(f"source must be one of {SOURCES}, got {source!r}")
    states = list(policy_rollout(config, layout))
    picks = np.sort(rng.choice(len(states), size=count, replace=len(states) < count))
    for t in picks:
        records.append(rollout_record(config, builder, layout, field, states[t], int(t)))
    return layout.obstacles, records


@dataclass(frozen=True)
class RolloutState:
    """One state of an episode that still has a live robot (state ``step`` = after
    ``step`` team steps), as :func:`policy_rollout` yields it.

    Attributes:
        step: env step of the state.
        positions: (N, 2) float64 metres.
        active: (N,) bool live robots.
        labels: (N,) int64 the env's expert labels (``infos[a]["expert_action"]``), -1
            for finished robots.
        distance: (N,) float64 geodesic distance to goal in metres, nan for finished
            robots.
        field: the world's distance field (the expert's; for the action costs).
        trails: (N, T, 2) float64 :attr:`MRPPParallelEnv.trails` (``T =
            trail_length``, (N, 0, 2) when it is 0).
        memory: (N, G, G) bool :attr:`MRPPParallelEnv.memory` ((N, 0, 0) when
            ``memory_scale`` is 0).
    """

    step: int
    positions: np.ndarray
    active: np.ndarray
    labels: np.ndarray
    distance: np.ndarray
    field: Any
    trails: np.ndarray
    memory: np.ndarray


def policy_rollout(
    config: EnvConfig, layout, policy: Callable[[dict, dict], dict] | None = None
) -> Iterator[RolloutState]:
    """Every state of one episode on ``layout`` that still has a live robot.

    The env runs with expert labels on; each state is yielded *before* the team acts on
    it. ``policy`` is a team policy ``policy(observations, infos) -> {agent: action}``
    over the live agents (default: the expert, :func:`mrpp_env.episode.expert_policy`),
    called once per state, after the state is yielded.
    """
    env = MRPPParallelEnv(config.replace(expert_labels=True))
    observations, infos = env.reset(options={"layout": layout})
    n = config.n_robots
    while env.agents:
        active = np.zeros(n, dtype=bool)
        labels = np.full(n, -1, dtype=np.int64)
        distance = np.full(n, np.nan)
        for agent in env.agents:
            i = env.possible_agents.index(agent)
            active[i] = True
            labels[i] = infos[agent]["expert_action"]
            distance[i] = infos[agent]["distance_to_goal"]
        yield RolloutState(
            env.num_steps,
            env.positions,
            active,
            labels,
            distance,
            env.distance_field,
            env.trails,
            env.memory,
        )
        live = env.agents
        if policy is None:
            actions = {a: infos[a]["expert_action"] for a in live}
        else:
            actions = policy({a: observations[a] for a in live}, {a: infos[a] for a in live})
        observations, _, _, _, infos = env.step(actions)
