"""The obstacle memory: every lidar hit a robot has recorded in the episode (beyond the
paper; ``EnvConfig.memory_scale = S > 0``).

A memoryless robot that walks into a dead end, turns and walks out sees open space
again and walks back in. The obstacle memory keeps what its lidar has hit, so the
dead end stays on its map after it leaves: the map memory whose value the knowing
expert ``"own-memory"`` measures (:mod:`mrpp_env.knowledge`), as an observation any
policy can read.

Storage
    Per robot a boolean world grid of ``G × G`` cells, ``G =
    config.memory_grid_size = ceil(arena_size / map_cell_size)``, cells of ``arena_size /
    G`` metres (the local map's cell, or just below it, so the grid tiles the arena
    exactly and the D4 symmetries map cells onto cells): ``memory[i, row, col]`` is True
    once a lidar hit point of robot ``i`` fell in the cell ``x ∈ [col·c, (col+1)·c)``,
    ``y ∈ [row·c, (row+1)·c)`` (points on the far wall in the last cell). Every ray
    shorter than ``lidar_range`` is a hit, except one that ends on a robot (within
    :data:`ROBOT_HIT_TOLERANCE` of a robot's circle, parked or live): teammates move,
    and the teammate channel shows them. Hits accumulate from ``reset`` (its scan
    included) for every robot observed at a step; nothing is ever forgotten.
Observation (the last local-map channel, :attr:`EnvConfig.memory_channel`)
    The centre of every marked cell, as an offset from the robot, drawn with value 1.0
    in a d × d map laid out like the local map but with cells ``S`` times larger, so it
    covers ``[-S·r_fov, S·r_fov]²`` (``S = 1``: the local map's own window, with what is
    occluded or out of range now). A drawn point is within half a memory cell of the
    hit, per axis.
Stored states (data sets) keep the grid bit-packed (:func:`pack`, :func:`unpack`).
"""

from __future__ import annotations

import math

import numpy as np

from mrpp_env._jit import njit
from mrpp_env.config import EnvConfig
from mrpp_env.lidar import ray_directions

__all__ = ["ROBOT_HIT_TOLERANCE", "empty", "pack", "remember", "unpack"]

ROBOT_HIT_TOLERANCE = 1e-4
"""Metres between a lidar end point and a robot's circle within which the hit is a
robot's (not remembered)."""


def empty(config: EnvConfig) -> np.ndarray:
    """(N, G, G) bool: the memory of a team that has seen nothing."""
    g = config.memory_grid_size
    return np.zeros((config.n_robots, g, g), dtype=np.bool_)


@njit
def _remember_kernel(ids, ranges, cos_t, sin_t, lidar_range, discs, reach, cell, near, memory):
    g = memory.shape[1]
    for row in range(ids.shape[0]):
        i = ids[row]
        ox = discs[i, 0]
        oy = discs[i, 1]
        n_near = 0  # the robots a ray of this scan can end on
        for j in range(discs.shape[0]):
            if j != i and math.hypot(discs[j, 0] - ox, discs[j, 1] - oy) <= lidar_range + reach:
                near[n_near] = j
                n_near += 1
        for k in range(ranges.shape[1]):
            r = ranges[row, k]
            if r >= lidar_range:
                continue
            x = ox + r * cos_t[k]
            y = oy + r * sin_t[k]
            on_robot = False
            for m in range(n_near):
                j = near[m]
                if math.hypot(x - discs[j, 0], y - discs[j, 1]) <= reach:
                    on_robot = True
                    break
            if on_robot:
                continue
            col = min(max(int(math.floor(x / cell)), 0), g - 1)
            line = min(max(int(math.floor(y / cell)), 0), g - 1)
            memory[i, line, col] = True


def remember(
    memory: np.ndarray,
    config: EnvConfig,
    positions: np.ndarray,
    ids: np.ndarray,
    lidar: np.ndarray,
) -> None:
    """Mark the lidar hits of robots ``ids`` in ``memory`` (in place).

    Args:
        memory: (N, G, G) bool, the team's memory (:func:`empty`).
        config: the env config (``lidar_range``, ``lidar_rays``, ``robot_radius``).
        positions: (N, 2) float64 centres of all robots in metres (the scanners, and
            the circles whose hits are not remembered).
        ids: (K,) int robots that scanned.
        lidar: (K, R) their ranges in metres.
    """
    cos_t, sin_t = ray_directions(config.lidar_rays)
    _remember_kernel(
        np.ascontiguousarray(ids, dtype=np.int64),
        np.ascontiguousarray(lidar, dtype=np.float64),
        cos_t,
        sin_t,
        float(config.lidar_range),
        np.ascontiguousarray(positions, dtype=np.float64),
        float(config.robot_radius) + ROBOT_HIT_TOLERANCE,
        config.arena_size / memory.shape[1],
        np.empty(len(positions), dtype=np.int64),  # work: the robots near one scanner
        memory,
    )


def pack(memory: np.ndarray) -> np.ndarray:
    """(…, G, G) bool → (…, ceil(G²/8)) uint8, the cells bit-packed row by row."""
    memory = np.asarray(memory, dtype=np.bool_)
    flat = memory.reshape(*memory.shape[:-2], -1)
    return np.packbits(flat, axis=-1)


def unpack(packed: np.ndarray, grid_size: int) -> np.ndarray:
    """Inverse of :func:`pack`: (…, B) uint8 → (…, G, G) bool with ``G = grid_size``.

    Raises:
        ValueError: ``B`` is not ``ceil(G²/8)``.
    """
    packed = np.asarray(packed, dtype=np.uint8)
    cells = grid_size * grid_size
    if packed.shape[-1] != (cells + 7) // 8:
        raise ValueError(
            f"a packed obstacle memory of grid size {grid_size} has {(cells + 7) // 8} "
            f"bytes per robot, got {packed.shape[-1]}"
        )
    flat = np.unpackbits(packed, axis=-1, count=cells).astype(np.bool_)
    return flat.reshape(*packed.shape[:-1], grid_size, grid_size)
