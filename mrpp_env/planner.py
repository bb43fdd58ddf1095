"""The expert's distance-to-goal oracle: geodesic distances on the static map.

The expert of the paper labels a robot at ``p`` with
``argmin_a [l_step + d(p + l_step·dir_a, G)]`` where ``d`` is the shortest-path length
to the goal ``G`` on the global map and a move that collides with an obstacle costs
infinity (DESIGN.md §4). Teammates are ignored: the expert is single-robot optimal on
the static map. This module provides ``d`` as a :class:`DistanceField` (one field per
goal and per map, never one search per query), the exact swept-disc move check
:func:`move_collides` and the labelling rule :func:`expert_actions`.

Configuration space
    A robot is a disc of radius ``r``; its centre must stay outside every obstacle
    inflated by ``inflation = r + margin`` and inside the box ``[inflation,
    W - inflation]²``. Each inflated rectangle is approximated from outside by its
    circumscribing convex octagon (:func:`mrpp_env.geometry.inflated_polygons`, which
    exceeds the exact rounded rectangle by at most ~8 % of the inflation at the corners).
    Octagons may overlap. "Blocked" means strictly inside an octagon (deeper than
    ``1e-9`` m); the boundary is free, so paths may touch and run along octagon edges.

:class:`VisibilityGraphPlanner` (default): exact geodesic distance
    Shortest paths among convex polygons bend only at polygon vertices, so the graph
    over the octagon vertices that lie inside the box and not strictly inside another
    octagon is enough (intersection points of overlapping octagons are concave corners
    of free space and never bend a shortest path). An edge ``(u, v)`` exists iff the
    segment is tangent to the octagons of both endpoints (a non-tangent edge can never
    lie on a shortest path; this prunes most pairs cheaply) and does not cross the
    interior of any octagon (Cyrus-Beck clipping against every octagon shrunk by
    ``1e-7`` m, after bounding-box culling). The box is convex, so segments between
    in-box points stay in it.

    Per goal, Dijkstra (dense, O(V²), V ≤ 8·M) runs from the goal over the graph, the
    goal being joined to the vertices it sees: ``D_g(v)`` for every vertex. For 15
    goals this is cheaper than the all-pairs vertex distances the design brief
    mentions (15 single-source runs instead of V of them) and gives the same answers.

    Query ``d(q, g)``: ``|q - g|`` if ``g`` is visible from ``q``, else
    ``min_v |q - v| + D_g(v)`` over vertices ``v`` visible from ``q``. The bounds
    ``|q - v| + D_g(v)`` are computed for all ``v`` and visibility is tested in
    increasing order of the bound, stopping at the first visible vertex (its bound is
    then exactly the minimum). Only vertices at which the segment from ``q`` is tangent
    to their octagon are candidates (the first bend of a shortest path is such a
    vertex), and when consecutive queries share a goal (the 9 candidate moves of one
    robot) the previous answer plus the hop between them bounds the next one, so
    vertices above that bound are never scanned; neither shortcut changes a result.
    All queries of one call run in a single numba kernel (~1.3 µs per query).

    Points in the inflation zone: robots may physically be closer to an obstacle than
    ``r + margin`` (a candidate move may also end there). Such a point, or one outside
    the box, is first projected onto the nearest free point (the nearest point of the
    boundary of the free space: a projection onto an octagon or box edge, or an
    intersection point of two such edges, precomputed at build time) and the projection
    distance is added to the geodesic from there. The result is finite, at least the
    straight-line distance, and grows as a point moves deeper into the zone, so the
    greedy expert steers out of it. A goal in the inflation zone is projected the same
    way at build time. If the projected point lies in a pocket disconnected from the
    goal the distance is ``inf``.

:class:`GridPlanner` (the paper's option)
    An 8-connected grid of nodes at the centres of ``resolution``-sized cells
    (0.05 m → 400 × 400 in a 20 m arena). A node is blocked if it is strictly inside an
    octagon or outside ``[inflation, W - inflation]²``; diagonal moves need both
    orthogonal neighbours free (no corner cutting). Dijkstra (numba, binary heap) per
    goal, seeded at the free nodes of the goal's cell with their Euclidean offsets,
    gives a field of shape ``(G, n, n)``. Query: bilinear interpolation of the field
    when the 4 surrounding nodes are finite, else ``min(field(node) + |q - node|)`` over
    the free nodes of the first ring of nodes around ``q`` that has a free one, plus two
    more rings (the nearest free nodes; ``inf`` if they cannot reach the goal). The grid overestimates geodesic length by up to ~8 % with a
    direction bias; it exists to reproduce the paper.

:func:`fine_grid_reference_distance`
    A slow, independent reference for tests: Dijkstra on a grid whose moves are all
    ``(dx, dy)`` with ``max(|dx|, |dy|) ≤ neighbourhood`` and ``gcd = 1``, each move's
    segment checked exactly against the same octagons. Its paths are valid paths, so it
    never underestimates; direction quantisation overestimates by < 0.5 % (for 5).

:func:`move_collides` uses the true obstacle rectangles (not the octagons) and the
robot radius: a move collides if the swept disc comes closer than ``r`` to a rectangle
or leaves ``[r, W - r]²``. A robot that already penetrates (pymunk allows ~1 cm) may
still make moves that do not increase the penetration; in free space the rule is
exactly the swept-disc test.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np
from numba import njit

from mrpp_env.config import STOP_ACTION, EnvConfig
from mrpp_env.geometry import ACTION_DIRECTIONS, inflated_polygons

__all__ = [
    "DistanceField",
    "GridPlanner",
    "VisibilityGraphPlanner",
    "build_distance_field",
    "expert_actions",
    "fine_grid_reference_distance",
    "move_collides",
]

EPS_FREE: float = 1e-9
"""A point is blocked only when it is deeper than this (metres) inside an octagon."""
EPS_SEGMENT: float = 1e-7
"""Octagons are shrunk by this (metres) for segment visibility tests (touching is free)."""


@runtime_checkable
class DistanceField(Protocol):
    """Geodesic distance to each goal of one map (the expert's oracle).

    Attributes:
        goals: (G, 2) float64 goal positions in metres.
    """

    goals: np.ndarray

    def distance(self, points: np.ndarray, goal_ids: np.ndarray) -> np.ndarray:
        """Geodesic distance on the static map.

        Args:
            points: (K, 2) positions in metres.
            goal_ids: (K,) int indices into ``goals``.

        Returns:
            (K,) float64 distances in metres; ``inf`` where the goal is unreachable.
        """
        ...


# ----------------------------------------------------------------------------- geometry


def _check_inputs(
    obstacles: np.ndarray, goals: np.ndarray, arena_size: float, inflation: float
) -> tuple[np.ndarray, np.ndarray]:
    obstacles = np.ascontiguousarray(obstacles, dtype=np.float64).reshape(-1, 5)
    goals = np.ascontiguousarray(goals, dtype=np.float64).reshape(-1, 2)
    if not (math.isfinite(inflation) and inflation > 0):
        raise ValueError(f"inflation must be a finite number > 0, got {inflation!r}")
    if not (math.isfinite(arena_size) and arena_size > 2 * inflation):
        raise ValueError(f"arena_size must be > 2 * inflation, got {arena_size!r}")
    return obstacles, goals


def _octagon_data(
    obstacles: np.ndarray, inflation: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Octagons and their half-planes.

    Returns:
        polys (M, 8, 2) ccw vertices; normals (M, 8, 2) outward unit normal of edge
        i → i+1 (long sides first); offsets (M, 8) with ``n·p <= offset`` inside;
        bbox (M, 7) ``[xmin, ymin, xmax, ymax, cx, cy, circumradius]``.
    """
    polys = np.ascontiguousarray(inflated_polygons(obstacles, inflation)).reshape(-1, 8, 2)
    edges = np.roll(polys, -1, axis=1) - polys
    normals = np.stack([edges[..., 1], -edges[..., 0]], axis=-1)
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    offsets = np.einsum("mij,mij->mi", normals, polys)
    # Test the four long sides first: clipping and inside tests exit earlier.
    order = [1, 3, 5, 7, 0, 2, 4, 6]
    normals = normals[:, order]
    offsets = offsets[:, order]
    centre = polys.mean(axis=1)
    radius = np.linalg.norm(polys - centre[:, None, :], axis=-1).max(axis=1, initial=0.0)
    bbox = np.concatenate([polys.min(axis=1), polys.max(axis=1), centre, radius[:, None]], axis=1)
    return (
        polys,
        np.ascontiguousarray(normals),
        np.ascontiguousarray(offsets),
        np.ascontiguousarray(bbox),
    )


@njit(cache=True)
def _segment_blocked(ax, ay, bx, by, normals, offsets, bbox, eps):  # pragma: no cover
    """True if segment a-b crosses the interior of an octagon shrunk by ``eps``."""
    xmin = min(ax, bx)
    xmax = max(ax, bx)
    ymin = min(ay, by)
    ymax = max(ay, by)
    dx = bx - ax
    dy = by - ay
    length = math.sqrt(dx * dx + dy * dy)
    for m in range(normals.shape[0]):
        if (
            xmax <= bbox[m, 0] + eps
            or xmin >= bbox[m, 2] - eps
            or ymax <= bbox[m, 1] + eps
            or ymin >= bbox[m, 3] - eps
        ):
            continue
        # Bounding circle against the segment's line.
        if abs(dx * (bbox[m, 5] - ay) - dy * (bbox[m, 4] - ax)) >= bbox[m, 6] * length:
            continue
        t0 = 0.0
        t1 = 1.0
        hit = True
        for i in range(normals.shape[1]):
            nx = normals[m, i, 0]
            ny = normals[m, i, 1]
            num = offsets[m, i] - eps - (nx * ax + ny * ay)
            den = nx * dx + ny * dy
            if den == 0.0:
                if num <= 0.0:
                    hit = False
                    break
            elif den > 0.0:
                t = num / den
                if t < t1:
                    t1 = t
            else:
                t = num / den
                if t > t0:
                    t0 = t
            if t0 >= t1:
                hit = False
                break
        if hit:
            return True
    return False


@njit(cache=True)
def _point_blocked(x, y, normals, offsets, bbox, eps):  # pragma: no cover
    """True if (x, y) is deeper than ``eps`` inside some octagon."""
    for m in range(normals.shape[0]):
        if x <= bbox[m, 0] or x >= bbox[m, 2] or y <= bbox[m, 1] or y >= bbox[m, 3]:
            continue
        inside = True
        for i in range(normals.shape[1]):
            if normals[m, i, 0] * x + normals[m, i, 1] * y - offsets[m, i] >= -eps:
                inside = False
                break
        if inside:
            return True
    return False


@njit(cache=True)
def _points_blocked(points, lo, hi, normals, offsets, bbox, eps):  # pragma: no cover
    """(K,) bool: outside the box [lo, hi]² (by more than eps) or strictly in an octagon."""
    out = np.zeros(points.shape[0], dtype=np.bool_)
    for k in range(points.shape[0]):
        x = points[k, 0]
        y = points[k, 1]
        if x < lo - eps or x > hi + eps or y < lo - eps or y > hi + eps:
            out[k] = True
        else:
            out[k] = _point_blocked(x, y, normals, offsets, bbox, eps)
    return out


@njit(cache=True)
def _boundary_crossings(polys, bbox, lo, hi, normals, offsets, eps):  # pragma: no cover
    """Free intersection points of octagon edges with each other and with the box sides.

    These (with the octagon vertices) are the corners of the free space's boundary;
    the projection of a blocked point onto free space may land on one of them.

    Returns:
        (P, 2) float64 points.
    """
    m_count = polys.shape[0]
    cap = 64
    out = np.empty((cap, 2))
    n = 0
    for a in range(m_count):
        for b in range(a, m_count + 1):
            if b < m_count:
                if b == a:
                    continue
                if (
                    bbox[a, 2] < bbox[b, 0]
                    or bbox[b, 2] < bbox[a, 0]
                    or bbox[a, 3] < bbox[b, 1]
                    or bbox[b, 3] < bbox[a, 1]
                ):
                    continue
                n_other = 8
            else:
                n_other = 4  # the four box sides
            for i in range(8):
                px = polys[a, i, 0]
                py = polys[a, i, 1]
                rx = polys[a, (i + 1) % 8, 0] - px
                ry = polys[a, (i + 1) % 8, 1] - py
                for j in range(n_other):
                    if b < m_count:
                        qx = polys[b, j, 0]
                        qy = polys[b, j, 1]
                        sx = polys[b, (j + 1) % 8, 0] - qx
                        sy = polys[b, (j + 1) % 8, 1] - qy
                    else:  # box side j from corner j to corner j + 1 (ccw from (lo, lo))
                        qx = lo if (j == 0 or j == 3) else hi
                        qy = lo if (j == 0 or j == 1) else hi
                        ex = lo if (j == 2 or j == 3) else hi
                        ey = lo if j == 0 else (hi if (j == 1 or j == 2) else lo)
                        sx = ex - qx
                        sy = ey - qy
                    den = rx * sy - ry * sx
                    if abs(den) < 1e-15:
                        continue
                    wx = qx - px
                    wy = qy - py
                    t = (wx * sy - wy * sx) / den
                    u = (wx * ry - wy * rx) / den
                    if t < 0.0 or t > 1.0 or u < 0.0 or u > 1.0:
                        continue
                    x = px + t * rx
                    y = py + t * ry
                    if x < lo - eps or x > hi + eps or y < lo - eps or y > hi + eps:
                        continue
                    if _point_blocked(x, y, normals, offsets, bbox, eps):
                        continue
                    if n == cap:
                        bigger = np.empty((2 * cap, 2))
                        bigger[:n] = out[:n]
                        out = bigger
                        cap *= 2
                    out[n, 0] = x
                    out[n, 1] = y
                    n += 1
    return out[:n].copy()


@njit(cache=True)
def _project_free(
    qx, qy, lo, hi, polys, normals, offsets, bbox, crossings, eps
):  # pragma: no cover
    """Nearest free point to q: ``(x, y, distance)``; distance 0 if q is free, inf if none."""
    cx = min(max(qx, lo), hi)
    cy = min(max(qy, lo), hi)
    if not _point_blocked(cx, cy, normals, offsets, bbox, eps):
        return cx, cy, math.hypot(qx - cx, qy - cy)
    best = np.inf
    bx = cx
    by = cy
    # Projections onto octagon edges.
    for m in range(polys.shape[0]):
        ddx = max(bbox[m, 0] - qx, 0.0, qx - bbox[m, 2])
        ddy = max(bbox[m, 1] - qy, 0.0, qy - bbox[m, 3])
        if math.hypot(ddx, ddy) >= best:
            continue
        for i in range(8):
            ax = polys[m, i, 0]
            ay = polys[m, i, 1]
            ex = polys[m, (i + 1) % 8, 0] - ax
            ey = polys[m, (i + 1) % 8, 1] - ay
            ll = ex * ex + ey * ey
            t = 0.0
            if ll > 0.0:
                t = min(max(((qx - ax) * ex + (qy - ay) * ey) / ll, 0.0), 1.0)
            px = ax + t * ex
            py = ay + t * ey
            d = math.hypot(qx - px, qy - py)
            if d >= best:
                continue
            if px < lo - eps or px > hi + eps or py < lo - eps or py > hi + eps:
                continue
            if _point_blocked(px, py, normals, offsets, bbox, eps):
                continue
            best = d
            bx = px
            by = py
    # Projections onto the box sides and its corners.
    for j in range(8):
        if j == 0:
            px, py = lo, cy
        elif j == 1:
            px, py = hi, cy
        elif j == 2:
            px, py = cx, lo
        elif j == 3:
            px, py = cx, hi
        elif j == 4:
            px, py = lo, lo
        elif j == 5:
            px, py = hi, lo
        elif j == 6:
            px, py = lo, hi
        else:
            px, py = hi, hi
        d = math.hypot(qx - px, qy - py)
        if d < best and not _point_blocked(px, py, normals, offsets, bbox, eps):
            best = d
            bx = px
            by = py
    # Corners of the free space's boundary.
    for j in range(crossings.shape[0]):
        d = math.hypot(qx - crossings[j, 0], qy - crossings[j, 1])
        if d < best:
            best = d
            bx = crossings[j, 0]
            by = crossings[j, 1]
    return bx, by, best


@njit(cache=True)
def _project_points(
    points, lo, hi, polys, normals, offsets, bbox, crossings, eps
):  # pragma: no cover
    """Vectorised :func:`_project_free`: (K, 2) points -> (K, 2) projections, (K,) distances."""
    k_count = points.shape[0]
    proj = np.empty((k_count, 2))
    dist = np.empty(k_count)
    for k in range(k_count):
        x, y, d = _project_free(
            points[k, 0], points[k, 1], lo, hi, polys, normals, offsets, bbox, crossings, eps
        )
        proj[k, 0] = x
        proj[k, 1] = y
        dist[k] = d
    return proj, dist


# ------------------------------------------------------------------- visibility graph


@njit(cache=True)
def _visibility_edges(verts, prev_v, next_v, normals, offsets, bbox, eps):  # pragma: no cover
    """(V, V) float64 edge lengths (inf where no edge) of the tangent visibility graph."""
    n = verts.shape[0]
    w = np.full((n, n), np.inf)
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
    return w


@njit(cache=True)
def _goal_vertex_distances(
    goals, goal_extra, verts, w, normals, offsets, bbox, eps
):  # pragma: no cover
    """(G, V) geodesic distance from every (projected) goal to every vertex (dense Dijkstra)."""
    g_count = goals.shape[0]
    n = verts.shape[0]
    out = np.full((g_count, n), np.inf)
    done = np.zeros(n, dtype=np.bool_)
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
    return out


@njit(cache=True)
def _sift_down(key, idx, i, size):  # pragma: no cover
    """Restore the min-heap property below position ``i`` of (key, idx)[:size]."""
    while True:
        left = 2 * i + 1
        if left >= size:
            return
        c = left
        if left + 1 < size and key[left + 1] < key[left]:
            c = left + 1
        if key[i] <= key[c]:
            return
        key[i], key[c] = key[c], key[i]
        idx[i], idx[c] = idx[c], idx[i]
        i = c


@njit(cache=True)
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
):  # pragma: no cover
    """(K,) geodesic distances of points (K, 2) to goals ``goal_ids`` (K,).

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
    n = goal_vertices.shape[1]
    out = np.empty(k_count)
    key = np.empty(n)
    idx = np.empty(n, dtype=np.int64)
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
                _sift_down(key, idx, i, size)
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
                _sift_down(key, idx, 0, size)
        out[k] = inner + extra + goal_extra[g]
        prev_g = g
        prev_x = qx
        prev_y = qy
        prev_inner = inner
    return out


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
        keep = ~_points_blocked(flat, lo, hi, normals, offsets, bbox, EPS_FREE)
        verts = np.ascontiguousarray(flat[keep])
        prev_v = np.ascontiguousarray(prev_all[keep])
        next_v = np.ascontiguousarray(next_all[keep])
        edge_length = _visibility_edges(
            verts,
            prev_v,
            next_v,
            normals,
            offsets,
            bbox,
            EPS_SEGMENT,
        )
        proj_goals, goal_offset = _project_points(
            goals, lo, hi, polys, normals, offsets, bbox, crossings, EPS_FREE
        )
        vertex_distance = _goal_vertex_distances(
            proj_goals, goal_offset, verts, edge_length, normals, offsets, bbox, EPS_SEGMENT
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
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        goal_ids = np.ascontiguousarray(goal_ids, dtype=np.int64).reshape(-1)
        if goal_ids.shape[0] != points.shape[0]:
            raise ValueError(
                f"points and goal_ids must have the same length, got {points.shape[0]} "
                f"and {goal_ids.shape[0]}"
            )
        if goal_ids.size and (goal_ids.min() < 0 or goal_ids.max() >= len(self.goals)):
            raise ValueError(f"goal_ids must be in [0, {len(self.goals)}), got {goal_ids}")
        return _visibility_query(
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
        )


# -------------------------------------------------------------------------- grid search


@njit(cache=True)
def _heap_update(hkey, hnode, hpos, size, node, key):  # pragma: no cover
    """Insert ``node`` with ``key`` or decrease its key; returns the new heap size."""
    i = hpos[node]
    if i < 0:
        i = size
        size += 1
        hnode[i] = node
        hpos[node] = i
    hkey[i] = key
    while i > 0:
        p = (i - 1) // 2
        if hkey[p] <= hkey[i]:
            break
        hkey[p], hkey[i] = hkey[i], hkey[p]
        hnode[p], hnode[i] = hnode[i], hnode[p]
        hpos[hnode[p]] = p
        hpos[hnode[i]] = i
        i = p
    return size


@njit(cache=True)
def _heap_pop(hkey, hnode, hpos, size):  # pragma: no cover
    """Pop the minimum: ``(node, key, new_size)``; the node's position becomes -2 (done)."""
    node = hnode[0]
    key = hkey[0]
    hpos[node] = -2
    size -= 1
    if size > 0:
        hkey[0] = hkey[size]
        hnode[0] = hnode[size]
        hpos[hnode[0]] = 0
        i = 0
        while True:
            left = 2 * i + 1
            if left >= size:
                break
            c = left
            if left + 1 < size and hkey[left + 1] < hkey[left]:
                c = left + 1
            if hkey[i] <= hkey[c]:
                break
            hkey[c], hkey[i] = hkey[i], hkey[c]
            hnode[c], hnode[i] = hnode[i], hnode[c]
            hpos[hnode[c]] = c
            hpos[hnode[i]] = i
            i = c
    return node, key, size


@njit(cache=True)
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


@njit(cache=True)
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
                    size = _heap_update(hkey, hnode, hpos, size, i * n + j, d)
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
                size = _heap_update(hkey, hnode, hpos, size, bi * n + bj, best)
        while size > 0:
            node, key, size = _heap_pop(hkey, hnode, hpos, size)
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
                    size = _heap_update(hkey, hnode, hpos, size, a * n + b, nd)
    return out


@njit(cache=True)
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
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        goal_ids = np.ascontiguousarray(goal_ids, dtype=np.int64).reshape(-1)
        if goal_ids.shape[0] != points.shape[0]:
            raise ValueError(
                f"points and goal_ids must have the same length, got {points.shape[0]} "
                f"and {goal_ids.shape[0]}"
            )
        if goal_ids.size and (goal_ids.min() < 0 or goal_ids.max() >= len(self.goals)):
            raise ValueError(f"goal_ids must be in [0, {len(self.goals)}), got {goal_ids}")
        return _grid_query(points, goal_ids, self.fields, self.blocked, self.resolution)


def build_distance_field(
    config: EnvConfig, obstacles: np.ndarray, goals: np.ndarray
) -> DistanceField:
    """The distance field of one map, chosen by ``config.planner``.

    Args:
        config: uses ``planner``, ``arena_size``, ``robot_radius``, ``planner_margin``
            (inflation = radius + margin) and ``grid_resolution``.
        obstacles: (M, 5) obstacle rows.
        goals: (G, 2) goal positions in metres.

    Returns:
        A :class:`VisibilityGraphPlanner` ("visibility") or :class:`GridPlanner` ("grid").
    """
    inflation = config.robot_radius + config.planner_margin
    if config.planner == "visibility":
        return VisibilityGraphPlanner.build(obstacles, goals, config.arena_size, inflation)
    if config.planner == "grid":
        return GridPlanner.build(
            obstacles, goals, config.arena_size, inflation, config.grid_resolution
        )
    raise ValueError(
        f"EnvConfig.planner must be one of ('visibility', 'grid'), got {config.planner!r}"
    )


# ----------------------------------------------------------------------- reference search


@njit(cache=True)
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
    size = _heap_update(hkey, hnode, hpos, 0, start, 0.0)
    while size > 0:
        node, key, size = _heap_pop(hkey, hnode, hpos, size)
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
            size = _heap_update(hkey, hnode, hpos, size, t, nd)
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


# --------------------------------------------------------------------------- the expert


@njit(cache=True)
def _segment_box_distance(ax, ay, bx, by, hx, hy):  # pragma: no cover
    """Distance from segment a-b to the axis-aligned box [-hx, hx] × [-hy, hy] (0 if they meet)."""
    # Slab test for intersection.
    dx = bx - ax
    dy = by - ay
    t0 = 0.0
    t1 = 1.0
    meets = True
    for axis in range(2):
        p = ax if axis == 0 else ay
        d = dx if axis == 0 else dy
        h = hx if axis == 0 else hy
        if d == 0.0:
            if p < -h or p > h:
                meets = False
                break
        else:
            ta = (-h - p) / d
            tb = (h - p) / d
            if ta > tb:
                ta, tb = tb, ta
            t0 = max(t0, ta)
            t1 = min(t1, tb)
            if t0 > t1:
                meets = False
                break
    if meets:
        return 0.0
    best = np.inf
    for px, py in ((ax, ay), (bx, by)):
        ex = max(abs(px) - hx, 0.0)
        ey = max(abs(py) - hy, 0.0)
        best = min(best, math.hypot(ex, ey))
    ll = dx * dx + dy * dy
    for cx, cy in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)):
        t = 0.0
        if ll > 0.0:
            t = min(max(((cx - ax) * dx + (cy - ay) * dy) / ll, 0.0), 1.0)
        best = min(best, math.hypot(ax + t * dx - cx, ay + t * dy - cy))
    return best


@njit(cache=True)
def _move_collides(
    positions, obstacles, directions, arena_size, radius, l_step
):  # pragma: no cover
    n = positions.shape[0]
    a_count = directions.shape[0]
    m_count = obstacles.shape[0]
    out = np.zeros((n, a_count), dtype=np.bool_)
    cos_a = np.cos(obstacles[:, 4])
    sin_a = np.sin(obstacles[:, 4])
    reach = np.empty(m_count)
    for m in range(m_count):
        reach[m] = 0.5 * math.hypot(obstacles[m, 2], obstacles[m, 3]) + radius + l_step
    lo = radius
    hi = arena_size - radius
    tiny = 1e-12
    near = np.empty(m_count, dtype=np.int64)
    for k in range(n):
        px = positions[k, 0]
        py = positions[k, 1]
        n_near = 0
        for m in range(m_count):
            ex = px - obstacles[m, 0]
            ey = py - obstacles[m, 1]
            if ex * ex + ey * ey <= reach[m] * reach[m]:
                near[n_near] = m
                n_near += 1
        for a in range(a_count):
            mx = directions[a, 0] * l_step
            my = directions[a, 1] * l_step
            if mx == 0.0 and my == 0.0:
                continue
            qx = px + mx
            qy = py + my
            # Walls: per axis, the end violates the box and worse than the start did.
            hit = False
            for s, e in ((px, qx), (py, qy)):
                v_end = max(lo - e, e - hi, 0.0)
                if v_end > 0.0 and v_end > max(lo - s, s - hi, 0.0) + tiny:
                    hit = True
            if not hit:
                for r in range(n_near):
                    m = near[r]
                    cx = obstacles[m, 0]
                    cy = obstacles[m, 1]
                    c = cos_a[m]
                    sn = sin_a[m]
                    ax = c * (px - cx) + sn * (py - cy)
                    ay = -sn * (px - cx) + c * (py - cy)
                    bx = c * (qx - cx) + sn * (qy - cy)
                    by = -sn * (qx - cx) + c * (qy - cy)
                    hx = 0.5 * obstacles[m, 2]
                    hy = 0.5 * obstacles[m, 3]
                    d = _segment_box_distance(ax, ay, bx, by, hx, hy)
                    if d < radius:
                        d0 = math.hypot(max(abs(ax) - hx, 0.0), max(abs(ay) - hy, 0.0))
                        if d0 >= radius or d < d0 - tiny:
                            hit = True
                            break
            out[k, a] = hit
    return out


def move_collides(
    positions: np.ndarray,
    obstacles: np.ndarray,
    arena_size: float,
    radius: float,
    l_step: float,
) -> np.ndarray:
    """Whether each action's straight move would hit an obstacle or a wall.

    A move of action ``a`` sweeps the disc from ``p`` to ``p + l_step·ACTION_DIRECTIONS[a]``;
    it collides if the segment's exact distance to an obstacle rectangle is below
    ``radius`` or its end leaves ``[radius, W - radius]²``. Stop (a = 8) never collides.
    A robot that already violates a clearance (physics allows ~1 cm of penetration) is
    only blocked by moves that make that violation worse, so it can always back off.

    Args:
        positions: (N, 2) robot centres in metres.
        obstacles: (M, 5) obstacle rows ``[cx, cy, length, width, angle]``.
        arena_size: W in metres.
        radius: robot radius in metres.
        l_step: step length in metres.

    Returns:
        (N, 9) bool, True where the move collides.
    """
    positions = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 2)
    obstacles = np.ascontiguousarray(obstacles, dtype=np.float64).reshape(-1, 5)
    return _move_collides(
        positions, obstacles, ACTION_DIRECTIONS, float(arena_size), float(radius), float(l_step)
    )


def expert_actions(
    field: DistanceField,
    positions: np.ndarray,
    goal_ids: np.ndarray,
    obstacles: np.ndarray,
    config: EnvConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """The expert's labels: greedy descent of the geodesic distance field.

    ``a* = argmin_a d(p + l_step·dir_a, G)`` over the 8 moves, a colliding move
    (:func:`move_collides` with the robot radius) costing infinity; this is the paper's
    ``argmin_a [l_step + d(P_a, G)]`` since ``l_step`` is constant. Ties go to the
    lowest index. As in the paper the expert stops only at the goal: ``STOP_ACTION``
    when the robot is within ``config.goal_tolerance`` (Euclidean) of its goal, or when
    every move collides. Stop is *not* a candidate elsewhere, so a robot in a local
    minimum of the 8-direction descent keeps moving (and its label never teaches a
    policy to freeze away from the goal).

    Args:
        field: the map's distance field.
        positions: (N, 2) robot centres in metres.
        goal_ids: (N,) int index of each robot's goal in ``field.goals``.
        obstacles: (M, 5) obstacle rows (for the move check).
        config: uses ``l_step``, ``goal_tolerance``, ``robot_radius``, ``arena_size``.

    Returns:
        actions (N,) int64 in ``0..8`` and distance_to_goal (N,) float64, the field's
        distance at the current positions (metres, inf if unreachable).
    """
    positions = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 2)
    goal_ids = np.ascontiguousarray(goal_ids, dtype=np.int64).reshape(-1)
    obstacles = np.ascontiguousarray(obstacles, dtype=np.float64).reshape(-1, 5)
    candidates, candidate_goals = _expert_candidates(
        positions, goal_ids, ACTION_DIRECTIONS, float(config.l_step)
    )
    cost = np.asarray(field.distance(candidates, candidate_goals), dtype=np.float64)
    collides = _move_collides(
        positions,
        obstacles,
        ACTION_DIRECTIONS,
        float(config.arena_size),
        float(config.robot_radius),
        float(config.l_step),
    )
    goals = np.ascontiguousarray(field.goals, dtype=np.float64)
    return _select_actions(
        cost, collides, positions, goals, goal_ids, float(config.goal_tolerance), STOP_ACTION
    )


@njit(cache=True)
def _expert_candidates(positions, goal_ids, directions, l_step):  # pragma: no cover
    """(9N, 2) candidate positions ``p + l_step·dir_a`` (robot-major) and their (9N,) goals."""
    n = positions.shape[0]
    a_count = directions.shape[0]
    points = np.empty((n * a_count, 2))
    ids = np.empty(n * a_count, dtype=np.int64)
    for k in range(n):
        for a in range(a_count):
            points[k * a_count + a, 0] = positions[k, 0] + l_step * directions[a, 0]
            points[k * a_count + a, 1] = positions[k, 1] + l_step * directions[a, 1]
            ids[k * a_count + a] = goal_ids[k]
    return points, ids


@njit(cache=True)
def _select_actions(
    cost, collides, positions, goals, goal_ids, tolerance, stop
):  # pragma: no cover
    """Argmin over non-colliding candidates (ties: lowest index) and the stop rules."""
    n = positions.shape[0]
    a_count = collides.shape[1]
    actions = np.empty(n, dtype=np.int64)
    distance = np.empty(n)
    for k in range(n):
        distance[k] = cost[k * a_count + stop]
        best = np.inf
        choice = stop
        for a in range(a_count):
            if a == stop:
                continue
            c = cost[k * a_count + a]
            if not collides[k, a] and c < best:
                best = c
                choice = a
        g = goal_ids[k]
        if math.hypot(positions[k, 0] - goals[g, 0], positions[k, 1] - goals[g, 1]) <= tolerance:
            choice = stop
        actions[k] = choice
    return actions, distance
