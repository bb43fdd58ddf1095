"""The paper's grid planner and the fine-grid reference used by tests (see
:mod:`mrpp_env.planner`)."""

from __future__ import annotations

import math

import numpy as np

from mrpp_env._jit import njit
from mrpp_env.planner._free_space import (
    EPS_FREE,
    EPS_SEGMENT,
    _check_inputs,
    _check_query,
    _octagon_data,
    _segment_blocked,
)
from mrpp_env.planner._heap import heap_pop, heap_update

# -------------------------------------------------------------------------- grid search


@njit
def _blocked_grid(n, res, offset, lo, hi, normals, offsets, bbox, eps):  # pragma: no cover
    """(n, n) bool, index [i, j] for the node (offset + i·res, offset + j·res)."""
    blocked = np.zeros((n, n), dtype=np.bool_)
    for i in range(n):
        x = offset + i * res
        for j in range(n):
            y = offset + j * res
            if x < lo - eps or x > hi + eps or y < lo - eps or y > hi + eps:
                blocked[i, j] = True
    for m in range(normals.shape[0]):
        i0 = max(int(math.floor((bbox[m, 0] - offset) / res)), 0)
        i1 = min(int(math.ceil((bbox[m, 2] - offset) / res)), n - 1)
        j0 = max(int(math.floor((bbox[m, 1] - offset) / res)), 0)
        j1 = min(int(math.ceil((bbox[m, 3] - offset) / res)), n - 1)
        for i in range(i0, i1 + 1):
            x = offset + i * res
            for j in range(j0, j1 + 1):
                if blocked[i, j]:
                    continue
                y = offset + j * res
                inside = True
                for e in range(normals.shape[1]):
                    if normals[m, e, 0] * x + normals[m, e, 1] * y - offsets[m, e] >= -eps:
                        inside = False
                        break
                if inside:
                    blocked[i, j] = True
    return blocked


@njit
def _grid_fields(blocked, res, goals):  # pragma: no cover
    """(G, n, n) 8-connected Dijkstra distance fields from each goal (cell-centre nodes)."""
    n = blocked.shape[0]
    g_count = goals.shape[0]
    out = np.full((g_count, n, n), np.inf)
    hkey = np.empty(n * n)
    hnode = np.empty(n * n, dtype=np.int64)
    hpos = np.empty(n * n, dtype=np.int64)
    di = np.array([1, -1, 0, 0, 1, 1, -1, -1])
    dj = np.array([0, 0, 1, -1, 1, -1, 1, -1])
    diag = res * math.sqrt(2.0)
    for g in range(g_count):
        dist = out[g]
        hpos[:] = -1
        size = 0
        fx = goals[g, 0] / res - 0.5
        fy = goals[g, 1] / res - 0.5
        i0 = min(max(int(math.floor(fx)), 0), n - 2)
        j0 = min(max(int(math.floor(fy)), 0), n - 2)
        for a in range(2):
            for b in range(2):
                i = i0 + a
                j = j0 + b
                if not blocked[i, j]:
                    d = math.hypot((i + 0.5) * res - goals[g, 0], (j + 0.5) * res - goals[g, 1])
                    dist[i, j] = d
                    size = heap_update(hkey, hnode, hpos, size, i * n + j, d)
        if size == 0:  # goal cell fully blocked: seed the nearest free node
            best = np.inf
            bi = -1
            bj = -1
            for i in range(n):
                for j in range(n):
                    if not blocked[i, j]:
                        d = math.hypot((i + 0.5) * res - goals[g, 0], (j + 0.5) * res - goals[g, 1])
                        if d < best:
                            best = d
                            bi = i
                            bj = j
            if bi >= 0:
                dist[bi, bj] = best
                size = heap_update(hkey, hnode, hpos, size, bi * n + bj, best)
        while size > 0:
            node, key, size = heap_pop(hkey, hnode, hpos, size)
            i = node // n
            j = node % n
            for e in range(8):
                a = i + di[e]
                b = j + dj[e]
                if a < 0 or a >= n or b < 0 or b >= n or blocked[a, b]:
                    continue
                if hpos[a * n + b] == -2:
                    continue
                if e >= 4:
                    if blocked[a, j] or blocked[i, b]:
                        continue
                    nd = key + diag
                else:
                    nd = key + res
                if nd < dist[a, b]:
                    dist[a, b] = nd
                    size = heap_update(hkey, hnode, hpos, size, a * n + b, nd)
    return out


@njit
def _grid_query(points, goal_ids, fields, blocked, res):  # pragma: no cover
    """(K,) interpolated grid distances (see :class:`GridPlanner`)."""
    n = fields.shape[1]
    k_count = points.shape[0]
    out = np.empty(k_count)
    for k in range(k_count):
        g = goal_ids[k]
        qx = points[k, 0]
        qy = points[k, 1]
        fx = qx / res - 0.5
        fy = qy / res - 0.5
        i0 = min(max(int(math.floor(fx)), 0), n - 2)
        j0 = min(max(int(math.floor(fy)), 0), n - 2)
        tx = min(max(fx - i0, 0.0), 1.0)
        ty = min(max(fy - j0, 0.0), 1.0)
        f00 = fields[g, i0, j0]
        f10 = fields[g, i0 + 1, j0]
        f01 = fields[g, i0, j0 + 1]
        f11 = fields[g, i0 + 1, j0 + 1]
        if f00 < np.inf and f10 < np.inf and f01 < np.inf and f11 < np.inf:
            out[k] = (1 - tx) * ((1 - ty) * f00 + ty * f01) + tx * ((1 - ty) * f10 + ty * f11)
            continue
        ci = min(max(int(round(fx)), 0), n - 1)
        cj = min(max(int(round(fy)), 0), n - 1)
        best = np.inf
        found_ring = -1
        ring = 0
        while ring < n:
            if found_ring >= 0 and ring > found_ring + 2:
                break
            for i in range(max(ci - ring, 0), min(ci + ring, n - 1) + 1):
                edge_i = i == ci - ring or i == ci + ring
                for j in range(max(cj - ring, 0), min(cj + ring, n - 1) + 1):
                    if not edge_i and j != cj - ring and j != cj + ring:
                        continue
                    if blocked[i, j]:
                        continue
                    if found_ring < 0:
                        found_ring = ring
                    d = fields[g, i, j] + math.hypot(qx - (i + 0.5) * res, qy - (j + 0.5) * res)
                    if d < best:
                        best = d
            ring += 1
        out[k] = best
    return out


class GridPlanner:
    """The paper's planner: 8-connected grid Dijkstra fields over inflated obstacles.

    See the module docstring for the grid, the seeding and the interpolation.

    Attributes:
        goals: (G, 2) float64 goal positions in metres.
        resolution: node spacing in metres.
        blocked: (n, n) bool, ``[i, j]`` for the node ``((i + 0.5)·res, (j + 0.5)·res)``.
        fields: (G, n, n) float64 distance of each node to each goal (inf: unreachable).
    """

    def __init__(
        self,
        *,
        goals: np.ndarray,
        arena_size: float,
        inflation: float,
        resolution: float,
        blocked: np.ndarray,
        fields: np.ndarray,
    ) -> None:
        self.goals = goals
        self.arena_size = float(arena_size)
        self.inflation = float(inflation)
        self.resolution = float(resolution)
        self.blocked = blocked
        self.fields = fields

    @classmethod
    def build(
        cls,
        obstacles: np.ndarray,
        goals: np.ndarray,
        arena_size: float,
        inflation: float,
        resolution: float = 0.05,
    ) -> GridPlanner:
        """Rasterise the inflated map and run one Dijkstra per goal.

        Args:
            obstacles: (M, 5) obstacle rows.
            goals: (G, 2) goal positions in metres.
            arena_size: W in metres.
            inflation: obstacle and wall inflation in metres.
            resolution: node spacing in metres (``n = round(W / resolution)`` per side).

        Returns:
            The planner (~0.5 s for 15 goals at 0.05 m).
        """
        obstacles, goals = _check_inputs(obstacles, goals, arena_size, inflation)
        if not (math.isfinite(resolution) and 0 < resolution <= arena_size / 4):
            raise ValueError(f"resolution must be in (0, arena_size / 4], got {resolution!r}")
        n = int(round(arena_size / resolution))
        res = arena_size / n
        _, normals, offsets, bbox = _octagon_data(obstacles, inflation)
        blocked = _blocked_grid(
            n, res, 0.5 * res, inflation, arena_size - inflation, normals, offsets, bbox, EPS_FREE
        )
        fields = _grid_fields(blocked, res, goals)
        return cls(
            goals=goals,
            arena_size=arena_size,
            inflation=inflation,
            resolution=res,
            blocked=blocked,
            fields=fields,
        )

    def distance(self, points: np.ndarray, goal_ids: np.ndarray) -> np.ndarray:
        """Interpolated grid distance from points to their goals.

        Args:
            points: (K, 2) positions in metres.
            goal_ids: (K,) int indices into ``goals``.

        Returns:
            (K,) float64 metres; ``inf`` where unreachable.
        """
        points, goal_ids = _check_query(points, goal_ids, len(self.goals))
        return _grid_query(points, goal_ids, self.fields, self.blocked, self.resolution)


# ----------------------------------------------------------------------- reference search


@njit
def _reference_search(
    free, res, start, goal, moves, normals, offsets, bbox, eps
):  # pragma: no cover
    n = free.shape[0]
    dist = np.full(n * n, np.inf)
    hkey = np.empty(n * n)
    hnode = np.empty(n * n, dtype=np.int64)
    hpos = np.full(n * n, -1, dtype=np.int64)
    lengths = np.empty(moves.shape[0])
    for e in range(moves.shape[0]):
        lengths[e] = res * math.hypot(moves[e, 0], moves[e, 1])
    dist[start] = 0.0
    size = heap_update(hkey, hnode, hpos, 0, start, 0.0)
    while size > 0:
        node, key, size = heap_pop(hkey, hnode, hpos, size)
        if node == goal:
            return key
        i = node // n
        j = node % n
        ax = i * res
        ay = j * res
        for e in range(moves.shape[0]):
            a = i + moves[e, 0]
            b = j + moves[e, 1]
            if a < 0 or a >= n or b < 0 or b >= n or not free[a, b]:
                continue
            t = a * n + b
            if hpos[t] == -2:
                continue
            nd = key + lengths[e]
            if nd >= dist[t]:
                continue
            if _segment_blocked(ax, ay, a * res, b * res, normals, offsets, bbox, eps):
                continue
            dist[t] = nd
            size = heap_update(hkey, hnode, hpos, size, t, nd)
    return np.inf


def fine_grid_reference_distance(
    obstacles: np.ndarray,
    arena_size: float,
    inflation: float,
    start: np.ndarray,
    goal: np.ndarray,
    resolution: float = 0.1,
    neighbourhood: int = 5,
) -> float:
    """Slow reference geodesic for tests: many-direction grid Dijkstra, exact segments.

    Nodes are ``(i·res, j·res)`` for ``i, j in 0..round(W / res)``; a node is free if it
    lies in ``[inflation, W - inflation]²`` and not strictly inside an inflated octagon.
    Moves are all ``(dx, dy)`` with ``max(|dx|, |dy|) <= neighbourhood`` and
    ``gcd(|dx|, |dy|) = 1``, each allowed iff its segment does not cross an octagon's
    interior (the same test as the visibility graph). Every path found is a valid path,
    so the result never underestimates the geodesic; direction quantisation
    overestimates it by < 0.5 % for ``neighbourhood = 5``.

    Args:
        obstacles: (M, 5) obstacle rows.
        arena_size: W in metres.
        inflation: obstacle and wall inflation in metres.
        start: (2,) start position, a grid node (metres).
        goal: (2,) goal position, a grid node (metres).
        resolution: node spacing in metres.
        neighbourhood: largest move along each axis, in nodes.

    Returns:
        Shortest-path length in metres; ``inf`` if unreachable or an endpoint is blocked.

    Raises:
        ValueError: if ``start`` or ``goal`` is not a grid node.
    """
    obstacles, _ = _check_inputs(obstacles, np.zeros((0, 2)), arena_size, inflation)
    n = int(round(arena_size / resolution)) + 1
    res = float(resolution)
    idx = []
    for name, p in (("start", start), ("goal", goal)):
        p = np.asarray(p, dtype=np.float64).reshape(2)
        ij = np.round(p / res).astype(np.int64)
        if np.any(np.abs(ij * res - p) > 1e-6) or np.any(ij < 0) or np.any(ij >= n):
            raise ValueError(f"{name} must be a node of the {res} m grid, got {p.tolist()}")
        idx.append(ij)
    _, normals, offsets, bbox = _octagon_data(obstacles, inflation)
    free = ~_blocked_grid(
        n, res, 0.0, inflation, arena_size - inflation, normals, offsets, bbox, EPS_FREE
    )
    (si, sj), (gi, gj) = idx
    if not (free[si, sj] and free[gi, gj]):
        return math.inf
    k = int(neighbourhood)
    moves = np.array(
        [
            (dx, dy)
            for dx in range(-k, k + 1)
            for dy in range(-k, k + 1)
            if (dx, dy) != (0, 0) and math.gcd(abs(dx), abs(dy)) == 1
        ],
        dtype=np.int64,
    )
    return float(
        _reference_search(
            free,
            res,
            int(si * n + sj),
            int(gi * n + gj),
            moves,
            normals,
            offsets,
            bbox,
            EPS_SEGMENT,
        )
    )
