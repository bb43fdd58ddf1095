"""The exact planner: visibility graph over inflated octagons (see :mod:`mrpp_env.planner`)."""

from __future__ import annotations

import math

import numpy as np

from mrpp_env._jit import njit
from mrpp_env.planner._free_space import (
    EPS_FREE,
    EPS_SEGMENT,
    _boundary_crossings,
    _check_inputs,
    _check_query,
    _octagon_data,
    _points_blocked_array,
    _project_free,
    _project_points,
    _segment_blocked,
)
from mrpp_env.planner._heap import sift_down

_NO_POSITIONS = np.empty(0, dtype=np.int64)

# ------------------------------------------------------------------- visibility graph


@njit
def _visibility_edges(verts, prev_v, next_v, normals, offsets, bbox, eps, w):  # pragma: no cover
    """Fill ``w`` (V, V), all ``inf`` on entry, with the edge lengths of the tangent
    visibility graph (inf where no edge)."""
    n = verts.shape[0]
    for u in range(n):
        w[u, u] = 0.0
    for u in range(n):
        ux = verts[u, 0]
        uy = verts[u, 1]
        pux = prev_v[u, 0] - ux
        puy = prev_v[u, 1] - uy
        nux = next_v[u, 0] - ux
        nuy = next_v[u, 1] - uy
        for v in range(u + 1, n):
            dx = verts[v, 0] - ux
            dy = verts[v, 1] - uy
            length = math.hypot(dx, dy)
            if length < 1e-12:
                w[u, v] = 0.0
                w[v, u] = 0.0
                continue
            tol = 1e-12 * length
            # Tangent at u: both polygon neighbours of u on the same side of the line.
            s1 = dx * puy - dy * pux
            s2 = dx * nuy - dy * nux
            if (s1 > tol and s2 < -tol) or (s1 < -tol and s2 > tol):
                continue
            pvx = prev_v[v, 0] - verts[v, 0]
            pvy = prev_v[v, 1] - verts[v, 1]
            nvx = next_v[v, 0] - verts[v, 0]
            nvy = next_v[v, 1] - verts[v, 1]
            s1 = dx * pvy - dy * pvx
            s2 = dx * nvy - dy * nvx
            if (s1 > tol and s2 < -tol) or (s1 < -tol and s2 > tol):
                continue
            if _segment_blocked(ux, uy, verts[v, 0], verts[v, 1], normals, offsets, bbox, eps):
                continue
            w[u, v] = length
            w[v, u] = length


@njit
def _goal_vertex_distances(
    goals, goal_extra, verts, w, normals, offsets, bbox, eps, out, done
):  # pragma: no cover
    """Fill ``out`` (G, V), all ``inf`` on entry, with the geodesic distance from every
    (projected) goal to every vertex (dense Dijkstra); ``done`` is (V,) bool work space."""
    g_count = goals.shape[0]
    n = verts.shape[0]
    for g in range(g_count):
        if not math.isfinite(goal_extra[g]):
            continue
        gx = goals[g, 0]
        gy = goals[g, 1]
        dist = out[g]
        for v in range(n):
            if not _segment_blocked(gx, gy, verts[v, 0], verts[v, 1], normals, offsets, bbox, eps):
                dist[v] = math.hypot(verts[v, 0] - gx, verts[v, 1] - gy)
        done[:] = False
        for _ in range(n):
            u = -1
            best = np.inf
            for v in range(n):
                if not done[v] and dist[v] < best:
                    best = dist[v]
                    u = v
            if u < 0:
                break
            done[u] = True
            for v in range(n):
                if not done[v]:
                    nd = best + w[u, v]
                    if nd < dist[v]:
                        dist[v] = nd


@njit
def _visibility_query(
    points,
    goal_ids,
    lo,
    hi,
    goal_vertices,
    goal_vertex_count,
    goals,
    goal_extra,
    polys,
    normals,
    offsets,
    bbox,
    crossings,
    eps_free,
    eps_seg,
    out,
    key,
    idx,
    no_pos,
):  # pragma: no cover
    """Fill ``out`` (K,) with the geodesic distances of points (K, 2) to goals
    ``goal_ids`` (K,); ``key`` (V,) float64 and ``idx`` (V,) int64 are the heap's work
    space, ``no_pos`` an empty int64 array (the heap tracks no positions).

    ``goal_vertices[g, j]`` = ``[x, y, prev_x, prev_y, next_x, next_y, D_g]`` of the
    ``goal_vertex_count[g]`` vertices reachable from goal ``g``, sorted by ``D_g``.
    Candidate vertices are those at which the segment from the query is tangent to the
    vertex's octagon (the first bend of a shortest path is such a vertex); they are
    popped from a min-heap of ``|q - v| + D_g(v)`` and the first visible one gives the
    exact distance. When the previous query had the same goal and sees this one,
    ``U = |q - q_prev| + d(q_prev)`` bounds the answer and vertices with a bound above
    ``U`` are never scanned; this cannot change the result (the popped prefix of the
    heap is the same), only the time.
    """
    k_count = points.shape[0]
    prev_g = -1
    prev_x = 0.0
    prev_y = 0.0
    prev_inner = np.inf
    for k in range(k_count):
        g = goal_ids[k]
        qx, qy, extra = _project_free(
            points[k, 0], points[k, 1], lo, hi, polys, normals, offsets, bbox, crossings, eps_free
        )
        gx = goals[g, 0]
        gy = goals[g, 1]
        inner = np.inf
        if not math.isfinite(extra + goal_extra[g]):
            pass
        elif not _segment_blocked(qx, qy, gx, gy, normals, offsets, bbox, eps_seg):
            inner = math.hypot(gx - qx, gy - qy)
        else:
            upper = np.inf
            if prev_g == g and prev_inner < np.inf:
                step = math.hypot(qx - prev_x, qy - prev_y)
                if step < 1.0 and not _segment_blocked(
                    qx, qy, prev_x, prev_y, normals, offsets, bbox, eps_seg
                ):
                    upper = step + prev_inner
            cut = upper * (1.0 + 1e-9) + 1e-12
            size = 0
            for j in range(goal_vertex_count[g]):
                dv = goal_vertices[g, j, 6]
                if dv > cut:
                    break
                vx = goal_vertices[g, j, 0]
                vy = goal_vertices[g, j, 1]
                dx = vx - qx
                dy = vy - qy
                if max(abs(dx), abs(dy)) + dv > cut:
                    continue
                s1 = dx * (goal_vertices[g, j, 3] - vy) - dy * (goal_vertices[g, j, 2] - vx)
                s2 = dx * (goal_vertices[g, j, 5] - vy) - dy * (goal_vertices[g, j, 4] - vx)
                if s1 * s2 < 0.0:  # both octagon neighbours strictly on opposite sides
                    tol = 1e-9 * (abs(dx) + abs(dy))
                    if (s1 > tol and s2 < -tol) or (s1 < -tol and s2 > tol):
                        continue
                bound = math.sqrt(dx * dx + dy * dy) + dv
                if bound > cut:
                    continue
                key[size] = bound
                idx[size] = j
                size += 1
            for i in range(size // 2 - 1, -1, -1):
                sift_down(key, idx, no_pos, i, size)
            inner = upper  # fallback, reached only through rounding
            while size > 0:
                j = idx[0]
                if not _segment_blocked(
                    qx,
                    qy,
                    goal_vertices[g, j, 0],
                    goal_vertices[g, j, 1],
                    normals,
                    offsets,
                    bbox,
                    eps_seg,
                ):
                    inner = key[0]
                    break
                size -= 1
                key[0] = key[size]
                idx[0] = idx[size]
                sift_down(key, idx, no_pos, 0, size)
        out[k] = inner + extra + goal_extra[g]
        prev_g = g
        prev_x = qx
        prev_y = qy
        prev_inner = inner


class VisibilityGraphPlanner:
    """Exact geodesic distance over octagon-inflated obstacles (the default expert).

    See the module docstring for the algorithm. Build with :meth:`build`.

    Attributes:
        goals: (G, 2) float64 goal positions (as given), metres.
        arena_size: W in metres.
        inflation: obstacle inflation in metres (robot radius + margin).
        polygons: (M, 8, 2) inflated octagons, counter-clockwise.
        vertices: (V, 2) graph vertices (free octagon vertices inside the box).
        edge_length: (V, V) edge lengths of the tangent visibility graph (inf: no edge).
        vertex_distance: (G, V) geodesic distance from each goal to each vertex.
        projected_goals: (G, 2) goals moved onto free space (equal to ``goals`` unless a
            goal lies in an inflation zone), with ``goal_offset`` (G,) the move length.
    """

    def __init__(
        self,
        *,
        goals: np.ndarray,
        arena_size: float,
        inflation: float,
        polygons: np.ndarray,
        normals: np.ndarray,
        offsets: np.ndarray,
        bbox: np.ndarray,
        crossings: np.ndarray,
        vertices: np.ndarray,
        goal_vertices: tuple[np.ndarray, np.ndarray],
        edge_length: np.ndarray,
        vertex_distance: np.ndarray,
        projected_goals: np.ndarray,
        goal_offset: np.ndarray,
    ) -> None:
        self.goals = goals
        self.arena_size = float(arena_size)
        self.inflation = float(inflation)
        self.polygons = polygons
        self._normals = normals
        self._offsets = offsets
        self._bbox = bbox
        self._crossings = crossings
        self.vertices = vertices
        self._goal_vertices, self._goal_vertex_count = goal_vertices
        self.edge_length = edge_length
        self.vertex_distance = vertex_distance
        self.projected_goals = projected_goals
        self.goal_offset = goal_offset
        self._lo = self.inflation
        self._hi = self.arena_size - self.inflation

    @classmethod
    def build(
        cls, obstacles: np.ndarray, goals: np.ndarray, arena_size: float, inflation: float
    ) -> VisibilityGraphPlanner:
        """Build the visibility graph and the per-goal vertex distances of one map.

        Args:
            obstacles: (M, 5) rows ``[cx, cy, length, width, angle]`` (metres, radians).
            goals: (G, 2) goal positions in metres.
            arena_size: W in metres; the arena is ``[0, W]²``.
            inflation: obstacle and wall inflation in metres (robot radius + margin).

        Returns:
            The planner (about 3 ms for 40 obstacles and 15 goals, once compiled).
        """
        obstacles, goals = _check_inputs(obstacles, goals, arena_size, inflation)
        arena_size = float(arena_size)
        inflation = float(inflation)
        lo, hi = inflation, arena_size - inflation
        polys, normals, offsets, bbox = _octagon_data(obstacles, inflation)
        crossings = _boundary_crossings(polys, bbox, lo, hi, normals, offsets, EPS_FREE)
        flat = polys.reshape(-1, 2)
        prev_all = np.roll(polys, 1, axis=1).reshape(-1, 2)
        next_all = np.roll(polys, -1, axis=1).reshape(-1, 2)
        keep = ~_points_blocked_array(flat, lo, hi, normals, offsets, bbox, EPS_FREE)
        verts = np.ascontiguousarray(flat[keep])
        prev_v = np.ascontiguousarray(prev_all[keep])
        next_v = np.ascontiguousarray(next_all[keep])
        edge_length = np.full((len(verts), len(verts)), np.inf)
        _visibility_edges(verts, prev_v, next_v, normals, offsets, bbox, EPS_SEGMENT, edge_length)
        proj_goals, goal_offset = _project_points(
            goals, lo, hi, polys, normals, offsets, bbox, crossings, EPS_FREE
        )
        vertex_distance = np.full((len(goals), len(verts)), np.inf)
        _goal_vertex_distances(
            proj_goals,
            goal_offset,
            verts,
            edge_length,
            normals,
            offsets,
            bbox,
            EPS_SEGMENT,
            vertex_distance,
            np.zeros(len(verts), dtype=np.bool_),
        )
        # Per goal, the reachable vertices sorted by distance, packed for the query kernel.
        order = np.argsort(vertex_distance, axis=1, kind="stable")
        per_vertex = np.concatenate([verts, prev_v, next_v], axis=1)  # (V, 6)
        goal_vertices = np.concatenate(
            [per_vertex[order], np.take_along_axis(vertex_distance, order, axis=1)[..., None]],
            axis=2,
        )
        goal_vertex_count = np.isfinite(vertex_distance).sum(axis=1).astype(np.int64)
        return cls(
            goals=goals,
            arena_size=arena_size,
            inflation=inflation,
            polygons=polys,
            normals=normals,
            offsets=offsets,
            bbox=bbox,
            crossings=crossings,
            vertices=verts,
            goal_vertices=(np.ascontiguousarray(goal_vertices), goal_vertex_count),
            edge_length=edge_length,
            vertex_distance=vertex_distance,
            projected_goals=proj_goals,
            goal_offset=goal_offset,
        )

    def distance(self, points: np.ndarray, goal_ids: np.ndarray) -> np.ndarray:
        """Geodesic distance from points to their goals.

        Args:
            points: (K, 2) positions in metres (anywhere; blocked points are projected).
            goal_ids: (K,) int indices into ``goals``.

        Returns:
            (K,) float64 metres; ``inf`` where the goal is unreachable.
        """
        points, goal_ids = _check_query(points, goal_ids, len(self.goals))
        out = np.empty(len(points))
        n_vertices = self._goal_vertices.shape[1]
        _visibility_query(
            points,
            goal_ids,
            self._lo,
            self._hi,
            self._goal_vertices,
            self._goal_vertex_count,
            self.projected_goals,
            self.goal_offset,
            self.polygons,
            self._normals,
            self._offsets,
            self._bbox,
            self._crossings,
            EPS_FREE,
            EPS_SEGMENT,
            out,
            np.empty(n_vertices),
            np.empty(n_vertices, dtype=np.int64),
            _NO_POSITIONS,
        )
        return out
