"""The tangent visibility graph of the exact planner (see :mod:`mrpp_env.planner`): its
edges among the free octagon vertices, in compressed rows, and each goal's distance to
every vertex along them (heap Dijkstra)."""

from __future__ import annotations

import math

import numpy as np

from mrpp_env._jit import njit
from mrpp_env._spatial import BoxGrid
from mrpp_env.planner._free_space import EPS_SEGMENT, _segment_blocked_grid
from mrpp_env.planner._heap import heap_pop, heap_update


@njit
def _visibility_edges(
    verts, prev_v, next_v, normals, offsets, bbox, eps, gmeta, gstart, gitems, eu, ev, ew
):  # pragma: no cover
    """The edges ``u < v`` of the tangent visibility graph with their lengths, written to
    ``eu``, ``ev`` (int64) and ``ew`` (float64), each (E_cap,), while they have room;
    returns their number E (call again with larger arrays when E > E_cap)."""
    n = verts.shape[0]
    cap = eu.shape[0]
    count = 0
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
            # Tangent at u: both polygon neighbours of u on the same side of the line.
            s1 = dx * puy - dy * pux
            s2 = dx * nuy - dy * nux
            # Cheap reject first (no hypot): |dx| + |dy| >= |d|, so ``wide`` exceeds the
            # tolerance below (by a relative 1e-7, far above rounding), and wide > 2e-24
            # means |d| > 1.4e-12 (the pair is not coincident).
            wide = 1.0000001e-12 * (abs(dx) + abs(dy))
            if wide > 2e-24 and ((s1 > wide and s2 < -wide) or (s1 < -wide and s2 > wide)):
                continue
            length = math.hypot(dx, dy)
            if length >= 1e-12:  # (coincident vertices are joined at length 0)
                tol = 1e-12 * length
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
                if _segment_blocked_grid(
                    ux, uy, verts[v, 0], verts[v, 1], normals, offsets, bbox, eps,
                    gmeta, gstart, gitems,
                ):  # fmt: skip
                    continue
            else:
                length = 0.0
            if count < cap:
                eu[count] = u
                ev[count] = v
                ew[count] = length
            count += 1
    return count


def _edge_lists(
    verts: np.ndarray,
    prev_v: np.ndarray,
    next_v: np.ndarray,
    normals: np.ndarray,
    offsets: np.ndarray,
    bbox: np.ndarray,
    grid: BoxGrid,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(E,) int64 ``u``, (E,) int64 ``v > u`` and (E,) float64 lengths of the edges"""
    cap = 16 * len(verts) + 64
    for _ in range(2):
        eu = np.empty(cap, dtype=np.int64)
        ev = np.empty(cap, dtype=np.int64)
        ew = np.empty(cap)
        count = _visibility_edges(
            verts, prev_v, next_v, normals, offsets, bbox, EPS_SEGMENT, *grid, eu, ev, ew
        )
        if count <= cap:
            break
        cap = count  # the second pass has room for all
    return eu[:count], ev[:count], ew[:count]


def _csr(
    n: int, eu: np.ndarray, ev: np.ndarray, ew: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Both directions of the edges in compressed-row form: ``start`` (n + 1,) int64,
    ``target`` (2E,) int64 and ``weight`` (2E,) float64, the edges of vertex ``u`` being
    ``start[u]:start[u + 1]`` (in increasing ``target`` order)."""
    src = np.concatenate([eu, ev])
    dst = np.concatenate([ev, eu])
    weight = np.concatenate([ew, ew])
    order = np.lexsort((dst, src))
    start = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(src, minlength=n), out=start[1:])
    return start, np.ascontiguousarray(dst[order]), np.ascontiguousarray(weight[order])


@njit
def _goal_vertex_distances(
    goals, goal_extra, verts, prev_v, next_v, start, target, weight, normals, offsets,
    bbox, eps, gmeta, gstart, gitems, out, hkey, hnode, hpos,
):  # pragma: no cover  # fmt: skip
    """Fill ``out`` (G, V), all ``inf`` on entry, with the distance from every (projected)
    goal to every vertex along the tangent visibility graph: Dijkstra with a binary heap
    over the compressed rows ``start``, ``target``, ``weight`` (:func:`_csr`), seeded
    with the vertices the goal sees *at which the segment from the goal is tangent to
    their octagon* (``prev_v``, ``next_v`` (V, 2): each vertex's polygon neighbours; the
    test and tolerance of :func:`_visibility_edges`);
    ``hkey`` (V,) float64, ``hnode`` and ``hpos`` (V,) int64 are the heap's work space.

    Why only tangent seeds: the last bend of a shortest path before the goal is a vertex
    where the segment to the goal is tangent, so every vertex that can start a shortest
    path (the tangent-from-the-query candidates of
    :func:`~mrpp_env.planner._graph_query._visibility_query`) gets its exact geodesic
    distance; a non-tangent vertex may get a longer value (or ``inf``),
    which the query's minimum never picks. The tangent test is a few multiplications
    and rejects most vertices (2 of an octagon's 8 are tangent from afar) before the
    line-of-sight test, which was 60 % of a 480-obstacle reset.

    The distances are those of a dense O(V²) Dijkstra on the same edges and seeds bit
    for bit:
    the final ``d[v]`` of any Dijkstra is ``min(seed_v, min_u fl(d[u] + w_uv))`` over
    all neighbours (a neighbour settled later has ``d[u] >= d[v]``, and
    ``fl(a + w) >= a`` for ``w >= 0``), a system whose Dijkstra solution is unique,
    whatever the order in which ties are settled.
    """
    g_count = goals.shape[0]
    n = verts.shape[0]
    for g in range(g_count):
        if not math.isfinite(goal_extra[g]):
            continue
        gx = goals[g, 0]
        gy = goals[g, 1]
        dist = out[g]
        hpos[:] = -1
        size = 0
        for v in range(n):
            dx = verts[v, 0] - gx
            dy = verts[v, 1] - gy
            length = math.hypot(dx, dy)
            tol = 1e-12 * length
            s1 = dx * (prev_v[v, 1] - verts[v, 1]) - dy * (prev_v[v, 0] - verts[v, 0])
            s2 = dx * (next_v[v, 1] - verts[v, 1]) - dy * (next_v[v, 0] - verts[v, 0])
            if (s1 > tol and s2 < -tol) or (s1 < -tol and s2 > tol):
                continue  # not tangent: no shortest path bends here last
            if _segment_blocked_grid(
                gx, gy, verts[v, 0], verts[v, 1], normals, offsets, bbox, eps,
                gmeta, gstart, gitems,
            ):  # fmt: skip
                continue
            dist[v] = length
            size = heap_update(hkey, hnode, hpos, size, v, dist[v])
        while size > 0:
            u, best, size = heap_pop(hkey, hnode, hpos, size)
            for e in range(start[u], start[u + 1]):
                v = target[e]  # (a settled v has dist[v] <= best <= nd: no update)
                nd = best + weight[e]
                if nd < dist[v]:
                    dist[v] = nd
                    size = heap_update(hkey, hnode, hpos, size, v, nd)
