"""The 8 symmetries of the square (the dihedral group D4) acting on worlds, observations
and expert labels. Numpy only (never torch).

Every frame of this project is world-aligned (a shared compass, :mod:`mrpp_env.observation`),
so an isometry of the arena that maps the square ``[0, W]²`` onto itself maps a world onto
another valid world, every robot's observation onto the observation it has there, and
the expert's choice onto the transformed choice. Element ``g`` is written ``(det, q)``:
``M_g = Rot(q·90°)·diag(1, det)``, so it maps a direction at angle ``θ`` (counter-clockwise
from +x) to ``det·θ + q·π/2``. ``g ∘ h`` (``h`` first) is ``(det_g·det_h, q_g + det_g·q_h
mod 4)``.

=====  =================  ====  ===  ==========================================
index  name               det   q    ``(x, y) ↦``
=====  =================  ====  ===  ==========================================
0      ``identity``       +1    0    ``(x, y)``
1      ``rot90``          +1    1    ``(-y, x)``
2      ``rot180``         +1    2    ``(-x, -y)``
3      ``rot270``         +1    3    ``(y, -x)``
4      ``flip_x``         -1    0    ``(x, -y)``   (mirror in the x axis)
5      ``flip_diag``      -1    1    ``(y, x)``    (mirror in y = x)
6      ``flip_y``         -1    2    ``(-x, y)``   (mirror in the y axis)
7      ``flip_antidiag``  -1    3    ``(-y, -x)``  (mirror in y = -x)
=====  =================  ====  ===  ==========================================

How each field transforms (an index map ``k ↦ π(k)`` means ``out[π(k)] = in[k]``):

======================================  ===================================================
field                                   image under ``g``
======================================  ===================================================
action / expert label ``a`` (0-8)       ``(det·a + 2q) mod 8`` for a move (direction
                                        ``a·π/4``), stop (8) stays 8, -1 (no robot) stays -1
``costs`` (…, 9) per action             columns permuted as the actions
``distance`` (geodesic, metres)         unchanged
``local_map`` (…, C, d, d)              cell ``(row, col)`` (centre ``(x, y)``, ``col``
                                        with +x, ``row`` with +y) moves to the cell of
                                        centre ``M_g (x, y)``; every channel alike (the
                                        own-trail channel 3 too)
``lidar`` (…, R)                        ray ``k`` (angle ``2πk/R``) ↦ ray
                                        ``(det·k + q·R/4) mod R``; ``R % 4 == 0`` needed
``goal`` (…, 2), ``neighbor_offset``    ``v ↦ M_g v`` (entries 0 / ±1: exact in float32)
(…, N, 2)
``neighbor_mask`` (…, N), ``visible``   unchanged (indexed by robot, not by direction)
graph ``edge_index``                    unchanged
graph ``edge_attr`` (E, 2) ``(r, θ)``   ``r`` unchanged, ``θ ↦ det·θ + q·π/2`` wrapped to
                                        (-π, π] (float64, then float32: within 1 float32
                                        ulp of the atan2 of the transformed offset; at
                                        ±π either sign may come out, as in the env)
world points (starts, positions,        ``p ↦ c + M_g (p - c)`` about the arena centre
goals, trail) (…, 2)                    ``c = (W/2, W/2)`` (NaN trail points stay NaN)
obstacles (M, 5) ``[cx, cy, l, w, a]``  centre as a point, ``a ↦ det·a + q·π/2 mod 2π``
obstacle ``memory`` (…, G, G)           re-indexed like a local map about the arena centre
                                        (the grid tiles ``[0, W]²``, so cells map onto
                                        cells; :mod:`mrpp_env.obstacle_memory`)
======================================  ===================================================

Two ways to transform a stored team state (:class:`~mrpp_env.datasets.Snapshot`):
:func:`transform_observation` acts on the observation arrays (a pure re-indexing), and
:func:`transform_snapshot` acts on the stored world state (points about the centre, lidar
re-indexed, labels and costs permuted), from which the observations are re-assembled by
the env's own rasteriser. They differ only where a point lies on a local-map cell border
(within float rounding): cells are half-open, ``[k·cell, (k+1)·cell)``, and a mirror maps
a border point's cell onto the *other* cell of the border. That happens for teammates on
a grid placement (lattice offsets such as 2 m are whole multiples of the 0.25 m cell) and
for lidar hits on the axis rays; :func:`transform_snapshot` reproduces the env's
convention there (it is what training augmentation uses,
``mrpp_agents.data.augment``), while :func:`transform_observation` moves such a point into the
neighbouring cell (``tests/mrpp_env/test_symmetry.py`` measures both). Which of the two
border cells a lattice teammate gets is decided by float rounding of the positions even
in the env itself: recomputing the starts as ``c + (p - c)`` (1e-15 m away) moves 22 of
526 teammate cells to a neighbouring cell (10 ``complex-grid`` worlds; 4 of 634 on
``walls-grid``), so :meth:`Symmetry.points` leaves the identity's points untouched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TypeVar

import numpy as np

from mrpp_env.config import STOP_ACTION
from mrpp_env.datasets.reader import Snapshot
from mrpp_env.graph import CommGraph
from mrpp_env.observation import OBSERVATION_KEYS, TeamObservation
from mrpp_env.world import WorldLayout

__all__ = [
    "ELEMENTS",
    "N_MOVES",
    "Symmetry",
    "by_name",
    "transform_graph",
    "transform_layout",
    "transform_observation",
    "transform_snapshot",
]

N_MOVES = 8
"""Move actions 0..7 (direction ``a·π/4``); action 8 is stop."""

_NAMES = ("identity", "rot90", "rot180", "rot270", "flip_x", "flip_diag", "flip_y", "flip_antidiag")

ObsT = TypeVar("ObsT", TeamObservation, dict)


@dataclass(frozen=True)
class Symmetry:
    """One element of D4 (module table): ``M = Rot(quarter_turns·90°)·diag(1, det)``.

    Attributes:
        index: 0..7, the row of the module table (``ELEMENTS[index]``).
        name: its name in the table.
        det: +1 (rotation) or -1 (reflection).
        quarter_turns: q in 0..3.
    """

    index: int
    name: str
    det: int
    quarter_turns: int

    @property
    def matrix(self) -> np.ndarray:
        """(2, 2) float64 ``M``, entries in {-1, 0, 1}."""
        rot = {
            0: ((1, 0), (0, 1)),
            1: ((0, -1), (1, 0)),
            2: ((-1, 0), (0, -1)),
            3: ((0, 1), (-1, 0)),
        }
        return np.array(rot[self.quarter_turns], dtype=np.float64) @ np.diag([1.0, self.det])

    @property
    def angle_offset(self) -> float:
        """``q·π/2``: the image of angle ``θ`` is ``det·θ + angle_offset``."""
        return self.quarter_turns * math.pi / 2

    def compose(self, first: Symmetry) -> Symmetry:
        """``self ∘ first``: apply ``first``, then ``self``."""
        det = self.det * first.det
        q = (self.quarter_turns + self.det * first.quarter_turns) % 4
        return ELEMENTS[q + (4 if det < 0 else 0)]

    @property
    def inverse(self) -> Symmetry:
        """The element ``h`` with ``h ∘ self = identity``."""
        q = (-self.quarter_turns) % 4 if self.det > 0 else self.quarter_turns
        return ELEMENTS[q + (4 if self.det < 0 else 0)]

    @property
    def action_permutation(self) -> np.ndarray:
        """(9,) int64: the image of each action (moves rotate / mirror, stop stays)."""
        moves = (self.det * np.arange(N_MOVES) + 2 * self.quarter_turns) % N_MOVES
        return np.append(moves, STOP_ACTION).astype(np.int64)

    def ray_permutation(self, n_rays: int) -> np.ndarray:
        """(n_rays,) int64: the image of each lidar ray (ray ``k`` at angle ``2πk/R``).

        Raises:
            ValueError: ``n_rays`` is not a positive multiple of 4 (a quarter turn would
                not map rays onto rays).
        """
        if isinstance(n_rays, bool) or not isinstance(n_rays, (int, np.integer)):
            raise ValueError(f"lidar_rays must be an integer, got {n_rays!r}")
        if n_rays <= 0 or n_rays % 4:
            raise ValueError(
                f"lidar_rays={n_rays} is not a positive multiple of 4: a quarter turn or a "
                "mirror of the square would not map lidar rays onto lidar rays, so the "
                "D4 symmetries cannot act on this lidar"
            )
        k = np.arange(n_rays, dtype=np.int64)
        return (self.det * k + self.quarter_turns * (n_rays // 4)) % n_rays

    # ------------------------------------------------------------------ arrays

    def labels(self, labels: np.ndarray) -> np.ndarray:
        """Image of actions (any shape, int): moves mapped, 8 stays 8, -1 stays -1."""
        labels = np.asarray(labels)
        table = self.action_permutation
        return np.where(labels >= 0, table[np.clip(labels, 0, STOP_ACTION)], labels).astype(
            labels.dtype
        )

    def per_action(self, values: np.ndarray) -> np.ndarray:
        """(…, 9) values per action (e.g. ``costs``, logits) with the columns permuted:
        ``out[..., π(a)] = values[..., a]``."""
        values = np.asarray(values)
        if values.shape[-1] != STOP_ACTION + 1:
            raise ValueError(f"per-action values must end in {STOP_ACTION + 1}, got {values.shape}")
        out = np.empty_like(values)
        out[..., self.action_permutation] = values
        return out

    def lidar(self, ranges: np.ndarray) -> np.ndarray:
        """(…, R) ranges with the rays re-indexed (``ray_permutation``)."""
        ranges = np.asarray(ranges)
        out = np.empty_like(ranges)
        out[..., self.ray_permutation(ranges.shape[-1])] = ranges
        return out

    def vectors(self, vectors: np.ndarray) -> np.ndarray:
        """(…, 2) vectors ``v ↦ M v`` (exact: each output is ± one input component)."""
        v = np.asarray(vectors)
        m = self.matrix.astype(np.int64)
        out = np.empty_like(v)
        for row in range(2):
            col = int(np.flatnonzero(m[row])[0])
            out[..., row] = v[..., col] if m[row, col] > 0 else -v[..., col]
        return out

    def points(self, points: np.ndarray, arena_size: float) -> np.ndarray:
        """(…, 2) float64 world points ``p ↦ c + M (p - c)``, ``c = (W/2, W/2)``."""
        if self.index == 0:  # exactly: c + (p - c) can differ from p in the last bit
            return np.array(points, dtype=np.float64, copy=True)
        c = 0.5 * float(arena_size)
        return self.vectors(np.asarray(points, dtype=np.float64) - c) + c

    def angles(self, angles: np.ndarray) -> np.ndarray:
        """Angles (radians, float64) ``θ ↦ det·θ + q·π/2``, not wrapped."""
        return self.det * np.asarray(angles, dtype=np.float64) + self.angle_offset

    def local_map(self, maps: np.ndarray) -> np.ndarray:
        """(…, d, d) maps (e.g. (K, 3, d, d)) with the cells moved: the cell of centre
        ``(x, y)`` goes to the cell of centre ``M (x, y)`` (``[..., row, col]``, row with
        +y, col with +x). A pure re-indexing: values are copied exactly."""
        maps = np.asarray(maps)
        d = maps.shape[-1]
        if maps.ndim < 2 or maps.shape[-2] != d:
            raise ValueError(f"local maps must end in (d, d), got shape {maps.shape}")
        # odd integer cell-centre coordinates u = 2·col - (d - 1), v = 2·row - (d - 1)
        grid = 2 * np.arange(d) - (d - 1)
        v_out, u_out = np.meshgrid(grid, grid, indexing="ij")
        # source of each output cell: M⁻¹ = Mᵀ (orthogonal)
        src = self.inverse.vectors(np.stack([u_out, v_out], axis=-1))
        cols, rows = (src[..., 0] + d - 1) // 2, (src[..., 1] + d - 1) // 2
        return maps[..., rows, cols]

    def edge_angles(self, theta: np.ndarray) -> np.ndarray:
        """Bearings (…,) in (-π, π] mapped and wrapped back to (-π, π] (float64 maths,
        the input's dtype out)."""
        theta = np.asarray(theta)
        mapped = self.angles(theta)
        wrapped = math.pi - np.mod(math.pi - mapped, 2 * math.pi)
        return wrapped.astype(theta.dtype)


ELEMENTS: tuple[Symmetry, ...] = tuple(
    Symmetry(i, _NAMES[i], 1 if i < 4 else -1, i % 4) for i in range(8)
)
"""The 8 elements in the module table's order (``ELEMENTS[0]`` is the identity)."""


def by_name(name: str) -> Symmetry:
    """The element called ``name`` (module table)."""
    if name not in _NAMES:
        raise ValueError(f"symmetry must be one of {_NAMES}, got {name!r}")
    return ELEMENTS[_NAMES.index(name)]


# ---------------------------------------------------------------------- structures


def transform_observation(obs: ObsT, g: Symmetry) -> ObsT:
    """The image of observations under ``g``: a :class:`TeamObservation` (robot_ids
    kept) or a dict holding some of :data:`~mrpp_env.observation.OBSERVATION_KEYS`
    (other keys are an error), batched or one robot's. Arrays keep their dtype."""
    ops = {
        "local_map": g.local_map,
        "lidar": g.lidar,
        "goal": g.vectors,
        "neighbor_mask": np.array,
        "neighbor_offset": g.vectors,
    }
    if isinstance(obs, TeamObservation):
        return replace(obs, **{k: ops[k](getattr(obs, k)) for k in OBSERVATION_KEYS})
    unknown = sorted(set(obs) - set(ops))
    if unknown:
        raise ValueError(f"transform_observation: unknown observation key(s) {unknown}")
    return {k: ops[k](v) for k, v in obs.items()}


def transform_graph(graph: CommGraph, g: Symmetry) -> CommGraph:
    """The image of a communication graph: same nodes and edges, bearings mapped."""
    attr = np.array(graph.edge_attr, copy=True)
    attr[:, 1] = g.edge_angles(attr[:, 1])
    return replace(graph, edge_attr=attr)


def transform_obstacles(obstacles: np.ndarray, g: Symmetry, arena_size: float) -> np.ndarray:
    """(M, 5) obstacle rows ``[cx, cy, length, width, angle]``: centres about the arena
    centre, angles mapped into [0, 2π)."""
    obs = np.array(obstacles, dtype=np.float64, copy=True).reshape(-1, 5)
    obs[:, :2] = g.points(obs[:, :2], arena_size)
    obs[:, 4] = np.mod(g.angles(obs[:, 4]), 2 * math.pi)
    return obs


def transform_layout(layout: WorldLayout, g: Symmetry, arena_size: float) -> WorldLayout:
    """The image of a whole world about the arena centre (obstacles, starts, goals)."""
    return WorldLayout(
        obstacles=transform_obstacles(layout.obstacles, g, arena_size),
        starts=g.points(layout.starts, arena_size),
        goals=g.points(layout.goals, arena_size),
    )


def transform_snapshot(snapshot: Snapshot, g: Symmetry) -> Snapshot:
    """The stored team state of the transformed world: obstacles, starts, positions,
    goals and trails about the arena centre, the obstacle memory's grid re-indexed about
    it, lidar rays re-indexed, ``visible`` / ``active`` / ``distance`` kept, labels and costs permuted. Its :meth:`~Snapshot.observations`
    are re-assembled by the env's rasteriser; the identity returns ``snapshot`` (module docstring: they follow the env's
    cell-border convention) and its :meth:`~Snapshot.graph` from the mapped positions.

    Raises:
        ValueError: the config's ``lidar_rays`` is not a multiple of 4.
    """
    if g.index == 0:
        return snapshot
    w = snapshot.config.arena_size
    return replace(
        snapshot,
        obstacles=transform_obstacles(snapshot.obstacles, g, w),
        starts=g.points(snapshot.starts, w),
        positions=g.points(snapshot.positions, w),
        goals=g.points(snapshot.goals, w),
        trail=None if snapshot.trail is None else g.points(snapshot.trail, w),
        memory=None if snapshot.memory is None else g.local_map(snapshot.memory),
        lidar=g.lidar(snapshot.lidar),
        labels=g.labels(snapshot.labels),
        costs=g.per_action(snapshot.costs),
    )
