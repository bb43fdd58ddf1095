"""Per-robot observations from the world state (never from pixels).

Every observation is a ``gymnasium.spaces.Dict`` of float32 arrays in the world-aligned
frame of the robot (shared compass, origin at the robot centre; no absolute position is
ever observed, so translating the world leaves every observation unchanged):

=================  ============  ==========================================================
key                shape         meaning
=================  ============  ==========================================================
``local_map``      (C, d, d)     ch 0 obstacle boundary: cells of lidar hit points (plus,
                                 with ``map_fov_arc``, the end points of rays that hit
                                 nothing, i.e. the field-of-view arc); ch 1 live teammates
                                 within ``r_fov`` in line of sight (obstacles occlude,
                                 teammates do not), the cell of their centre; ch 2 the goal
                                 cell when ``|goal| <= r_fov``, else the outermost cell of
                                 the map along the goal bearing (value 1, or with
                                 ``goal_observation="exact"`` ``r_fov / |goal|``);
                                 ch 3, only with ``trail_length = T > 0`` (beyond the
                                 paper): the robot's own trail (below); last, only
                                 with ``memory_scale = S > 0`` (beyond the paper):
                                 its obstacle memory at ``S`` times the cell size
                                 (:mod:`mrpp_env.obstacle_memory`). ``C`` =
                                 ``config.map_channels``: 3, +1 with the trail, +1
                                 with the memory.
``lidar``          (R,)          ranges in metres, ``lidar_range`` where nothing is hit.
``goal``           (2,)          (dx, dy) to the goal in metres, shortened to length
                                 ``r_fov`` when farther (direction only outside the FOV;
                                 ``goal_observation="exact"``: never shortened).
``neighbor_mask``  (N,)          1 for live teammates closer than ``r_com`` (indexed as
                                 ``possible_agents``; 0 for self and finished robots).
``neighbor_offset``(N, 2)        (dx, dy) to those teammates in metres, 0 elsewhere.
=================  ============  ==========================================================

Local-map layout: ``local_map[c, row, col]`` covers ``[-r_fov, r_fov]²`` around the
robot with cells of ``2·r_fov/d`` metres; ``col`` grows with +x (east) and ``row`` grows
with +y (north), so cell ``(row, col)`` spans x ∈ [-r_fov + col·cell, -r_fov +
(col+1)·cell) and likewise y with ``row``. Points on the far border fall in the last
cell. Cells hold 1.0 where marked, else 0.0.

Own trail (channel 3, ``trail_length = T > 0``): the robot's positions at the *start* of
each of its last ``T`` steps — after step ``t-1``, ``t-2``, …, ``t-T`` when it is about
to take step ``t+1`` (never the current position) — as offsets from its current centre,
in the cells above (points off the map are not drawn). Age ``k`` (1 = the previous
position) is drawn with value ``1 - (k-1)/T`` (newest 1.0, oldest ``1/T``); where ages
share a cell the larger value stays. A robot with fewer than ``T`` past steps draws what
it has; at reset the trail is empty. ``trails`` arrays hold those positions as (K, T, 2)
world points, age ``k`` in column ``k-1``, NaN where there is none
(:func:`trail_positions`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from mrpp_env import obstacle_memory
from mrpp_env._jit import njit
from mrpp_env.config import EnvConfig
from mrpp_env.lidar import lidar_scan, line_of_sight, ray_directions

OBSERVATION_KEYS: tuple[str, ...] = (
    "local_map",
    "lidar",
    "goal",
    "neighbor_mask",
    "neighbor_offset",
)


def observation_space(config: EnvConfig) -> spaces.Dict:
    """The per-agent observation space of ``config`` (see the module table)."""
    d = config.local_map_size
    n = config.n_robots
    reach = max(config.r_com, config.r_fov)
    goal_reach = config.r_fov if config.goal_observation == "clipped" else config.arena_size
    return spaces.Dict(
        {
            "local_map": spaces.Box(0.0, 1.0, shape=(config.map_channels, d, d), dtype=np.float32),
            "lidar": spaces.Box(
                0.0, config.lidar_range, shape=(config.lidar_rays,), dtype=np.float32
            ),
            "goal": spaces.Box(-goal_reach, goal_reach, shape=(2,), dtype=np.float32),
            "neighbor_mask": spaces.Box(0.0, 1.0, shape=(n,), dtype=np.float32),
            "neighbor_offset": spaces.Box(-reach, reach, shape=(n, 2), dtype=np.float32),
        }
    )


@dataclass(frozen=True)
class TeamObservation:
    """Observations of the live robots, batched.

    Attributes:
        robot_ids: (K,) int64 indices (into ``possible_agents``) of the live robots.
        local_map: (K, C, d, d) float32, ``C = config.map_channels``.
        lidar: (K, R) float32 metres.
        goal: (K, 2) float32 metres.
        neighbor_mask: (K, N) float32.
        neighbor_offset: (K, N, 2) float32 metres.
    """

    robot_ids: np.ndarray
    local_map: np.ndarray
    lidar: np.ndarray
    goal: np.ndarray
    neighbor_mask: np.ndarray
    neighbor_offset: np.ndarray

    def agent(self, row: int) -> dict[str, np.ndarray]:
        """The observation dict of the ``row``-th live robot (views, not copies)."""
        return {key: getattr(self, key)[row] for key in OBSERVATION_KEYS}


@njit
def _cell(v, half, cell, d):
    i = int(math.floor((v + half) / cell))
    if i == d and v <= half:  # exactly on the far border
        i = d - 1
    return i


@njit
def _rasterise_kernel(
    ranges,
    cos_t,
    sin_t,
    lidar_range,
    fov_arc,
    visible_offsets,
    visible_mask,
    goal_cells,
    goal_values,
    half,
    out,
):
    k_rows, n_rays = ranges.shape
    d = out.shape[2]
    cell = 2.0 * half / d
    for row in range(k_rows):
        for k in range(n_rays):
            r = ranges[row, k]
            if r >= lidar_range and not fov_arc:
                continue
            x = r * cos_t[k]
            y = r * sin_t[k]
            cx = _cell(x, half, cell, d)
            cy = _cell(y, half, cell, d)
            if 0 <= cx < d and 0 <= cy < d:
                out[row, 0, cy, cx] = 1.0
        for j in range(visible_mask.shape[1]):
            if visible_mask[row, j]:
                cx = _cell(visible_offsets[row, j, 0], half, cell, d)
                cy = _cell(visible_offsets[row, j, 1], half, cell, d)
                if 0 <= cx < d and 0 <= cy < d:
                    out[row, 1, cy, cx] = 1.0
        out[row, 2, goal_cells[row, 1], goal_cells[row, 0]] = goal_values[row]


@njit
def _memory_kernel(memory, centres, cell_world, half, channel, out):
    d = out.shape[2]
    cell = 2.0 * half / d
    g = memory.shape[1]
    for row in range(memory.shape[0]):
        for line in range(g):
            for col in range(g):
                if not memory[row, line, col]:
                    continue
                cx = _cell((col + 0.5) * cell_world - centres[row, 0], half, cell, d)
                cy = _cell((line + 0.5) * cell_world - centres[row, 1], half, cell, d)
                if 0 <= cx < d and 0 <= cy < d:
                    out[row, channel, cy, cx] = 1.0


@njit
def _trail_kernel(offsets, half, channel, out):
    k_rows, length = offsets.shape[0], offsets.shape[1]
    d = out.shape[2]
    cell = 2.0 * half / d
    for row in range(k_rows):
        for age in range(length):  # column ``age`` is age ``age + 1``
            x = offsets[row, age, 0]
            y = offsets[row, age, 1]
            if not (math.isfinite(x) and math.isfinite(y)):
                continue
            cx = _cell(x, half, cell, d)
            cy = _cell(y, half, cell, d)
            if 0 <= cx < d and 0 <= cy < d:
                value = 1.0 - age / length
                if value > out[row, channel, cy, cx]:
                    out[row, channel, cy, cx] = value


def trail_positions(trajectories, ids: np.ndarray, length: int) -> np.ndarray:
    """The trails of robots ``ids`` (module docstring, "Own trail") from their
    trajectories.

    Args:
        trajectories: per robot, its positions so far (its start first, the current
            position last), each (2,) metres.
        ids: (K,) int robots.
        length: ``T``.

    Returns:
        (K, T, 2) float64 world points: column ``k-1`` the position ``k`` steps ago,
        NaN where the robot has fewer than ``k`` steps.
    """
    ids = np.asarray(ids, dtype=np.int64)
    out = np.full((len(ids), length, 2), np.nan)
    for row, i in enumerate(ids):
        past = trajectories[i][-1 - length : -1][::-1]  # newest (age 1) first
        if len(past):
            out[row, : len(past)] = np.asarray(past, dtype=np.float64)
    return out


def goal_cells(goal_offsets: np.ndarray, r_fov: float, d: int) -> np.ndarray:
    """Map cell (col, row) of the goal channel for each (K, 2) goal offset (metres).

    Inside the FOV the goal's own cell; outside, the goal bearing is followed to the
    map's outer ring (the square border ``max(|x|, |y|) = r_fov``). Returns (K, 2) int64.
    """
    g = np.asarray(goal_offsets, dtype=np.float64).reshape(-1, 2)
    dist = np.hypot(g[:, 0], g[:, 1])
    inf_norm = np.maximum(np.abs(g).max(axis=1), 1e-12)
    outside = dist > r_fov
    g = np.where(outside[:, None], g * (r_fov / inf_norm)[:, None], g)
    cell = 2.0 * r_fov / d
    idx = np.floor((g + r_fov) / cell).astype(np.int64)
    return np.clip(idx, 0, d - 1)


def goal_channel_values(goal_offsets: np.ndarray, config: EnvConfig) -> np.ndarray:
    """(K,) float64 value of each robot's goal cell: 1, or ``r_fov / |goal|`` beyond the
    FOV when ``config.goal_observation == "exact"``."""
    g = np.asarray(goal_offsets, dtype=np.float64).reshape(-1, 2)
    dist = np.hypot(g[:, 0], g[:, 1])
    if config.goal_observation == "clipped":
        return np.ones(len(g))
    return np.where(dist > config.r_fov, config.r_fov / np.maximum(dist, 1e-12), 1.0)


def decode_goal_channel(goal_channel: np.ndarray, config: EnvConfig) -> np.ndarray:
    """The goal offset (dx, dy) in metres that a local map's goal channel encodes: the
    centre of its marked cell, pushed out to ``r_fov / value`` along that cell's bearing
    when the value is below 1 (``goal_observation="exact"``). This is what a policy that
    reads only the local map can know about its goal (the information ceiling of
    :mod:`mrpp_env.datasets.ceiling` plans with it).

    Args:
        goal_channel: (d, d) channel 2 of one local map.
        config: the env config (``r_fov``).

    Returns:
        (2,) float64 metres.
    """
    channel = np.asarray(goal_channel)
    row, col = np.unravel_index(int(np.argmax(channel)), channel.shape)
    value = float(channel[row, col])
    if value <= 0.0:
        raise ValueError("decode_goal_channel: the goal channel has no marked cell")
    cell = 2.0 * config.r_fov / channel.shape[0]
    centre = np.array([(col + 0.5) * cell - config.r_fov, (row + 0.5) * cell - config.r_fov])
    if value < 1.0:
        centre = centre / max(float(np.hypot(*centre)), 1e-12) * (config.r_fov / value)
    return centre


class ObservationBuilder:
    """Computes :class:`TeamObservation` for a fixed world (obstacles) and config.

    Args:
        config: the env config.
        segments: (S, 4) lidar segments (obstacle edges + walls).
        occluders: (S', 4) segments that block line of sight (obstacle edges).
    """

    def __init__(self, config: EnvConfig, segments: np.ndarray, occluders: np.ndarray) -> None:
        self.config = config
        self.segments = np.ascontiguousarray(segments, dtype=np.float64)
        self.occluders = np.ascontiguousarray(occluders, dtype=np.float64)

    def lidar(self, positions: np.ndarray, robot: int) -> np.ndarray:
        """(R,) float64 lidar ranges of one robot in metres."""
        cfg = self.config
        return lidar_scan(
            np.array([robot]),
            positions,
            cfg.robot_radius,
            self.segments,
            cfg.lidar_rays,
            cfg.lidar_range,
        )[0]

    def sense(
        self, positions: np.ndarray, active: np.ndarray, ids: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The raw sensing of robots ``ids``: what a stored snapshot must keep.

        Args:
            positions: (N, 2) float64 centres of all robots (parked ones occlude lidar).
            active: (N,) bool live robots (the teammates that can be seen).
            ids: (K,) int observers.

        Returns:
            ``(lidar, visible)``: (K, R) float32 ranges in metres and (K, N) bool, live
            teammate ``j`` within ``r_fov`` with a clear line of sight from ``ids[k]``.
        """
        cfg = self.config
        ids = np.asarray(ids, dtype=np.int64)
        ranges = lidar_scan(
            ids, positions, cfg.robot_radius, self.segments, cfg.lidar_rays, cfg.lidar_range
        )
        offsets = positions[None, :, :] - positions[ids][:, None, :]
        dist = np.hypot(offsets[..., 0], offsets[..., 1])
        teammate = active[None, :] & (ids[:, None] != np.arange(len(positions))[None, :])
        rows, cols = np.nonzero(teammate & (dist <= cfg.r_fov))
        visible = np.zeros((len(ids), len(positions)), dtype=np.bool_)
        if len(rows):
            visible[rows, cols] = line_of_sight(positions, ids[rows], cols, self.occluders)
        return ranges.astype(np.float32), visible

    def build(
        self,
        positions: np.ndarray,
        goals: np.ndarray,
        active: np.ndarray,
        observers: np.ndarray | None = None,
        trails: np.ndarray | None = None,
        memory: np.ndarray | None = None,
    ) -> TeamObservation:
        """Observe the robots (:meth:`sense`, then :func:`assemble_observations`).

        Args:
            positions: (N, 2) float64 centres of all robots (parked ones occlude lidar).
            goals: (N, 2) float64 goals.
            active: (N,) bool live robots: the teammates that appear in ``neighbor_*``
                and map channel 1.
            observers: (N,) bool robots to observe for; default ``active`` (the env
                also observes for robots that finished in this step).
            trails: (K, T, 2) float64 trails of the observers (module docstring; needed
                when ``config.trail_length > 0``, ignored otherwise).
            memory: (N, G, G) bool the team's obstacle memory (needed when
                ``config.memory_scale > 0``, ignored otherwise): the observers' hits
                of this scan are added to it **in place** before it is drawn.

        Returns:
            The observers' :class:`TeamObservation` (rows in robot-index order).
        """
        ids = np.flatnonzero(active if observers is None else observers).astype(np.int64)
        lidar, visible = self.sense(positions, active, ids)
        rows = None
        if self.config.memory_scale:
            if memory is None:
                raise ValueError("EnvConfig.memory_scale > 0 needs the team's memory")
            obstacle_memory.remember(memory, self.config, positions, ids, lidar)
            rows = memory[ids]
        return assemble_observations(
            self.config, positions, goals, active, ids, lidar, visible, trails, rows
        )


def assemble_observations(
    config: EnvConfig,
    positions: np.ndarray,
    goals: np.ndarray,
    active: np.ndarray,
    ids: np.ndarray,
    lidar: np.ndarray,
    visible: np.ndarray,
    trails: np.ndarray | None = None,
    memory: np.ndarray | None = None,
) -> TeamObservation:
    """Observations from the raw sensing of :meth:`ObservationBuilder.sense`.

    Deterministic and exact: the env and a stored data set snapshot that keep
    ``positions``, ``goals``, ``active``, ``lidar`` (float32) and ``visible`` give
    bit-identical observations.

    Args:
        config: the env config.
        positions: (N, 2) float64 robot centres; goals: (N, 2) float64.
        active: (N,) bool live robots (teammates in ``neighbor_*``).
        ids: (K,) int observers.
        lidar: (K, R) float32 ranges in metres.
        visible: (K, N) bool teammates drawn in map channel 1.
        trails: (K, T, 2) float64 world points of the observers' trails (module
            docstring, "Own trail"; NaN rows where there is none), with ``T =
            config.trail_length``; required when it is > 0, ignored at 0.
        memory: (K, G, G) bool the observers' obstacle memories
            (:mod:`mrpp_env.obstacle_memory`, this scan's hits included); required when
            ``config.memory_scale > 0``, ignored at 0.

    Raises:
        ValueError: ``trails`` / ``memory`` missing or of another shape while
            ``trail_length`` / ``memory_scale`` is > 0.
    """
    cfg = config
    ids = np.asarray(ids, dtype=np.int64)
    positions = np.asarray(positions, dtype=np.float64)
    n = len(positions)
    offsets = positions[None, :, :] - positions[ids][:, None, :]  # (K, N, 2)
    dist = np.hypot(offsets[..., 0], offsets[..., 1])
    teammate = np.asarray(active)[None, :] & (ids[:, None] != np.arange(n)[None, :])
    neighbor = teammate & (dist < cfg.r_com)
    goal = np.asarray(goals, dtype=np.float64)[ids] - positions[ids]
    d = cfg.local_map_size
    maps = np.zeros((len(ids), cfg.map_channels, d, d), dtype=np.float32)
    cos_t, sin_t = ray_directions(cfg.lidar_rays)
    _rasterise_kernel(
        np.ascontiguousarray(lidar, dtype=np.float64),
        cos_t,
        sin_t,
        float(cfg.lidar_range),
        bool(cfg.map_fov_arc),
        offsets,
        np.ascontiguousarray(visible, dtype=np.bool_),
        goal_cells(goal, cfg.r_fov, cfg.local_map_size),
        goal_channel_values(goal, cfg),
        float(cfg.r_fov),
        maps,
    )
    if cfg.trail_length:
        _draw_trails(cfg, positions[ids], trails, maps)
    if cfg.memory_scale:
        _draw_memory(cfg, positions[ids], memory, maps)
    goal_len = np.hypot(goal[:, 0], goal[:, 1])
    scale = np.minimum(1.0, cfg.r_fov / np.maximum(goal_len, 1e-12))
    if cfg.goal_observation == "exact":
        scale = np.ones_like(scale)
        bound = cfg.arena_size
    else:
        bound = cfg.r_fov
    return TeamObservation(
        robot_ids=ids,
        local_map=maps,
        lidar=np.asarray(lidar, dtype=np.float32),
        goal=np.clip(goal * scale[:, None], -bound, bound).astype(np.float32),
        neighbor_mask=neighbor.astype(np.float32),
        neighbor_offset=np.where(neighbor[..., None], offsets, 0.0).astype(np.float32),
    )


def _draw_trails(
    config: EnvConfig, centres: np.ndarray, trails: np.ndarray | None, maps: np.ndarray
) -> None:
    """Channel 3 of ``maps`` (K, 4, d, d) from ``trails`` (K, T, 2) around ``centres``."""
    shape = (len(centres), config.trail_length, 2)
    if trails is None or np.shape(trails) != shape:
        got = None if trails is None else np.shape(trails)
        raise ValueError(
            f"EnvConfig.trail_length={config.trail_length} needs trails of shape {shape} "
            f"(K observers, T, 2), got {got}"
        )
    offsets = np.asarray(trails, dtype=np.float64) - centres[:, None, :]
    _trail_kernel(np.ascontiguousarray(offsets), float(config.r_fov), config.trail_channel, maps)


def _draw_memory(
    config: EnvConfig, centres: np.ndarray, memory: np.ndarray | None, maps: np.ndarray
) -> None:
    """The memory channel of ``maps`` (K, C, d, d) from ``memory`` (K, G, G)."""
    g = config.memory_grid_size
    shape = (len(centres), g, g)
    if memory is None or np.shape(memory) != shape:
        got = None if memory is None else np.shape(memory)
        raise ValueError(
            f"EnvConfig.memory_scale={config.memory_scale} needs obstacle memories of shape "
            f"{shape} (K observers, G, G), got {got}"
        )
    _memory_kernel(
        np.ascontiguousarray(memory, dtype=np.bool_),
        np.ascontiguousarray(centres, dtype=np.float64),
        config.arena_size / g,
        float(config.memory_scale * config.r_fov),
        config.memory_channel,
        maps,
    )
