"""The exact planner's distance query (see :mod:`mrpp_env.planner`): the per-goal vertex
layouts (:class:`QueryLayout`: sorted scan or cells) and the best-first kernel that
answers ``d(q, g)`` from the per-goal vertex distances of the tangent graph."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from mrpp_env._jit import njit
from mrpp_env._spatial import cell_index
from mrpp_env.planner._free_space import (
    _point_blocked,
    _point_blocked_grid,
    _project_free,
    _segment_blocked,
    _segment_blocked_grid,
)
from mrpp_env.planner._heap import heap_build, heap_drop, heap_push, sift_down


@njit
def _cell_bounds(qx, qy, g, cut, cell_min, gmeta, ckey, cidx):  # pragma: no cover
    """Heap (``ckey``, ``cidx``) of the cells whose lower bound on ``|q - v| + D_g(v)``
    over their vertices, ``dist(q, cell) + min_v D_g(v)``, is at most ``cut``; returns its
    size. The bound is lowered by 1e-9 m and a relative 1e-12 so that rounding of a
    vertex's own bound can never put it below its cell's."""
    ox = gmeta[0]
    oy = gmeta[1]
    c = gmeta[2]
    nx = int(gmeta[3])
    ny = int(gmeta[4])
    size = 0
    for j in range(ny):
        y0 = oy + j * c
        ey = max(y0 - qy, 0.0, qy - (y0 + c))
        for i in range(nx):
            dmin = cell_min[g, j * nx + i]
            if dmin == np.inf:
                continue
            x0 = ox + i * c
            ex = max(x0 - qx, 0.0, qx - (x0 + c))
            lb = max(math.sqrt(ex * ex + ey * ey) - 1e-9, 0.0) + dmin
            lb -= 1e-12 * lb
            if lb > cut:
                continue
            ckey[size] = lb
            cidx[size] = j * nx + i
            size += 1
    heap_build(ckey, cidx, size)
    return size


@njit
def _visibility_query(
    points,
    goal_ids,
    lo,
    hi,
    scan,
    goal_vertices,
    goal_vertex_count,
    vertex_data,
    layout,
    vertex_cell_start,
    perm,
    goal_distance,
    cell_min,
    goals,
    goal_extra,
    polys,
    normals,
    offsets,
    bbox,
    crossings,
    eps_free,
    eps_seg,
    gmeta,
    gstart,
    gitems,
    out,
    key,
    idx,
    ckey,
    cidx,
):  # pragma: no cover
    """Fill ``out`` (K,) with the geodesic distances of points (K, 2) to goals
    ``goal_ids`` (K,), through one of the two vertex layouts of :class:`QueryLayout`
    (the other one's arrays are empty):

    * ``scan`` (sorted scan): ``goal_vertices[g, j]`` = ``[x, y, prev_x, prev_y,
      next_x, next_y, D_g]`` of the ``goal_vertex_count[g]`` vertices reachable from
      goal ``g``, sorted by ``D_g``; every candidate up to the cut-off joins a heap at
      once (heap entries: positions ``j`` in that list).
    * cells (``scan`` False): the V vertices ``vertex_data`` (V, 6) ``[x, y, prev_x,
      prev_y, next_x, next_y]`` grouped by the cells of the grid ``layout``: for goal
      ``g`` the vertices of cell ``c`` are ``perm[g, vertex_cell_start[c]:
      vertex_cell_start[c + 1]]``, by increasing ``D_g`` (``goal_distance[g, ...]``,
      inf: unreachable), and ``cell_min[g, c]`` is the least; a cell's vertices join
      the candidate heap only when its lower bound (:func:`_cell_bounds`) comes up, so
      the vertices far from any near-shortest path are never looked at (heap entries:
      vertex ids).

    ``gmeta``, ``gstart``, ``gitems`` are the octagons' :class:`~mrpp_env._spatial.BoxGrid`
    (one cell: the plain segment test of every octagon). ``key``, ``idx`` (V,) and
    ``ckey``, ``cidx`` (cells,) are heap work space.

    The answer is ``min |q - v| + D_g(v)`` over the vertices ``v`` visible from ``q`` at
    which the segment from ``q`` is tangent to ``v``'s octagon (the first bend of a
    shortest path is such a vertex): candidates are popped in increasing order of that
    bound, and the first visible one gives it. (The tangent test is written out in
    both layouts' loops: as a compiled call, even of scalars only, or inlined by numba,
    it cost 30-40 % of a query at the default size.) When the
    previous query had the same goal and sees this one, ``U = |q - q_prev| + d(q_prev)``
    bounds the answer and cells and vertices above ``U`` are skipped. Neither layout
    nor the bound changes the result (the answer is the least bound of a visible
    candidate, whichever were looked at), only the time.
    """
    k_count = points.shape[0]
    plain = gstart.shape[0] == 2  # (one-cell octagon grid: the plain segment test)
    no_pos = idx[:0]  # (the untracked heaps' empty positions, one view for the call)
    prev_g = -1
    prev_x = 0.0
    prev_y = 0.0
    prev_inner = np.inf
    for k in range(k_count):
        g = goal_ids[k]
        # A free point (the common case) is its own projection: the first test of
        # :func:`~mrpp_env.planner._free_space._project_free`, written out (a call with
        # its 13 arguments per query cost more).
        px = points[k, 0]
        py = points[k, 1]
        qx = min(max(px, lo), hi)
        qy = min(max(py, lo), hi)
        if not (
            _point_blocked(qx, qy, normals, offsets, bbox, eps_free)
            if plain
            else _point_blocked_grid(
                qx, qy, normals, offsets, bbox, eps_free, gmeta, gstart, gitems
            )
        ):
            extra = math.hypot(px - qx, py - qy)
        else:
            qx, qy, extra = _project_free(
                px, py, lo, hi, polys, normals, offsets, bbox, crossings, eps_free,
                gmeta, gstart, gitems,
            )  # fmt: skip
        gx = goals[g, 0]
        gy = goals[g, 1]
        inner = np.inf
        if not math.isfinite(extra + goal_extra[g]):
            pass
        elif not (
            _segment_blocked(qx, qy, gx, gy, normals, offsets, bbox, eps_seg)
            if plain
            else _segment_blocked_grid(
                qx, qy, gx, gy, normals, offsets, bbox, eps_seg, gmeta, gstart, gitems
            )
        ):
            inner = math.hypot(gx - qx, gy - qy)
        else:
            upper = np.inf
            if prev_g == g and prev_inner < np.inf:
                step = math.hypot(qx - prev_x, qy - prev_y)
                if step < 1.0 and not (
                    _segment_blocked(qx, qy, prev_x, prev_y, normals, offsets, bbox, eps_seg)
                    if plain
                    else _segment_blocked_grid(
                        qx,
                        qy,
                        prev_x,
                        prev_y,
                        normals,
                        offsets,
                        bbox,
                        eps_seg,
                        gmeta,
                        gstart,
                        gitems,
                    )
                ):
                    upper = step + prev_inner
            cut = upper * (1.0 + 1e-9) + 1e-12
            size = 0
            n_cells = 0
            if scan:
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
                    if s1 * s2 < 0.0:  # (the tangent test, as below)
                        tol = 1e-9 * (abs(dx) + abs(dy))
                        if (s1 > tol and s2 < -tol) or (s1 < -tol and s2 > tol):
                            continue
                    bound = math.sqrt(dx * dx + dy * dy) + dv
                    if bound > cut:
                        continue
                    key[size] = bound
                    idx[size] = j
                    size += 1
                for i in range(size // 2 - 1, -1, -1):  # (heapify, as heap_build)
                    sift_down(key, idx, no_pos, i, size)
            else:
                n_cells = _cell_bounds(qx, qy, g, cut, cell_min, layout, ckey, cidx)
            inner = upper  # fallback, reached only through rounding
            while size > 0 or n_cells > 0:
                if size > 0 and (n_cells == 0 or key[0] <= ckey[0]):
                    j = idx[0]
                    if scan:
                        vx = goal_vertices[g, j, 0]
                        vy = goal_vertices[g, j, 1]
                    else:
                        vx = vertex_data[j, 0]
                        vy = vertex_data[j, 1]
                    if not (
                        _segment_blocked(qx, qy, vx, vy, normals, offsets, bbox, eps_seg)
                        if plain
                        else _segment_blocked_grid(
                            qx, qy, vx, vy, normals, offsets, bbox, eps_seg, gmeta, gstart, gitems
                        )
                    ):
                        inner = key[0]
                        break
                    size -= 1  # (heap_drop / heap_build written out: the calls cost ~8 %)
                    if size > 0:
                        key[0] = key[size]
                        idx[0] = idx[size]
                        sift_down(key, idx, no_pos, 0, size)
                    continue
                c = cidx[0]
                n_cells = heap_drop(ckey, cidx, n_cells)
                for jj in range(vertex_cell_start[c], vertex_cell_start[c + 1]):
                    dv = goal_distance[g, jj]
                    if dv > cut:
                        break  # (the cell's vertices are sorted by distance)
                    j = perm[g, jj]
                    vx = vertex_data[j, 0]
                    vy = vertex_data[j, 1]
                    dx = vx - qx
                    dy = vy - qy
                    if max(abs(dx), abs(dy)) + dv > cut:
                        continue
                    s1 = dx * (vertex_data[j, 3] - vy) - dy * (vertex_data[j, 2] - vx)
                    s2 = dx * (vertex_data[j, 5] - vy) - dy * (vertex_data[j, 4] - vx)
                    if s1 * s2 < 0.0:  # both octagon neighbours strictly on opposite sides
                        tol = 1e-9 * (abs(dx) + abs(dy))
                        if (s1 > tol and s2 < -tol) or (s1 < -tol and s2 > tol):
                            continue
                    bound = math.sqrt(dx * dx + dy * dy) + dv
                    if bound > cut:
                        continue
                    size = heap_push(key, idx, size, j, bound)
        out[k] = inner + extra + goal_extra[g]
        prev_g = g
        prev_x = qx
        prev_y = qy
        prev_inner = inner


@njit
def _cells_kernel(points, meta, nx, ny, out):  # pragma: no cover
    inv = 1.0 / meta[2]
    for k in range(points.shape[0]):
        out[k] = cell_index(points[k, 1], meta[1], inv, ny) * nx + cell_index(
            points[k, 0], meta[0], inv, nx
        )


VERTICES_PER_CELL: int = 24
"""About this many vertices per cell of the query's cell layout (a choice: fewer cells
cost less to bound, smaller ones prune more)."""

QUERY_CELLS_MIN_VERTICES: int = 300
"""From this many graph vertices on, distance queries use the cell layout of
:class:`QueryLayout`; below it, the sorted scan. Measured in one process, the layouts
alternating (9 moves per robot, 3 worlds): at 30-40 obstacles in 20 m (180-250
vertices) the scan costs 6-9 % less per query, at 60 obstacles in 28 m (~360) the cells
10 % less, at 480 in 80 m 28 % less. Both give the same distances bit for bit."""


class QueryLayout(NamedTuple):
    """The per-goal vertex data of the distance query (:func:`_visibility_query`); the
    arrays of the layout not in use are empty.

    Attributes:
        scan: True for the sorted scan, False for the cell layout.
        goal_vertices: scan: (G, V, 7) float64 per goal the vertices ``[x, y, prev_x,
            prev_y, next_x, next_y, D_g]`` by increasing ``D_g`` (metres).
        goal_vertex_count: scan: (G,) int64 vertices reachable from each goal.
        vertex_data: (V, 6) float64 ``[x, y, prev_x, prev_y, next_x, next_y]`` in vertex
            order (both layouts).
        meta: cells: (5,) the square grid over the vertices (as
            :class:`~mrpp_env._spatial.BoxGrid`'s), about V / :data:`VERTICES_PER_CELL`
            cells.
        cell_start: cells: (C + 1,) int64 offsets of each cell's vertices.
        perm: cells: (G, V) int64 per goal the vertices cell by cell and by increasing
            distance within a cell.
        goal_distance: cells: (G, V) float64 their distances in that order (inf:
            unreachable).
        cell_min: cells: (G, C) float64 each cell's least distance (inf: none).
    """

    scan: bool
    goal_vertices: np.ndarray
    goal_vertex_count: np.ndarray
    vertex_data: np.ndarray
    meta: np.ndarray
    cell_start: np.ndarray
    perm: np.ndarray
    goal_distance: np.ndarray
    cell_min: np.ndarray


def _query_layout(
    vertices: np.ndarray,
    prev_next: np.ndarray,
    vertex_distance: np.ndarray,
    scan: bool | None = None,
) -> QueryLayout:
    """The :class:`QueryLayout` of (V, 2) ``vertices``, (V, 4) ``prev_next`` and (G, V)
    ``vertex_distance``; ``scan`` ``None``: the sorted scan below
    :data:`QUERY_CELLS_MIN_VERTICES` vertices."""
    n = len(vertices)
    g_count = len(vertex_distance)
    if scan is None:
        scan = n < QUERY_CELLS_MIN_VERTICES
    vertex_data = np.ascontiguousarray(np.concatenate([vertices, prev_next], axis=1))
    if scan:
        order = np.argsort(vertex_distance, axis=1, kind="stable")
        goal_vertices = np.ascontiguousarray(
            np.concatenate(
                [
                    vertex_data[order],
                    np.take_along_axis(vertex_distance, order, axis=1)[..., None],
                ],
                axis=2,
            )
        )
        count = np.isfinite(vertex_distance).sum(axis=1).astype(np.int64)
        no_int = np.zeros((g_count, 0), dtype=np.int64)
        no_float = np.zeros((g_count, 0))
        return QueryLayout(
            True, goal_vertices, count, vertex_data, np.array([0.0, 0.0, 1.0, 1.0, 1.0]),
            np.zeros(1, dtype=np.int64), no_int, no_float, no_float,
        )  # fmt: skip
    side = max(1, int(round(math.sqrt(n / VERTICES_PER_CELL))))
    lo = vertices.min(axis=0) - 1e-6 if n else np.zeros(2)
    extent = float(np.max(vertices.max(axis=0) + 1e-6 - lo)) if n else 1.0
    meta = np.array([lo[0], lo[1], max(extent / side, 1e-6), float(side), float(side)])
    cells = np.empty(n, dtype=np.int64)
    _cells_kernel(vertex_data[:, :2], meta, side, side, cells)
    order = np.argsort(cells, kind="stable")
    cell_start = np.zeros(side * side + 1, dtype=np.int64)
    np.cumsum(np.bincount(cells, minlength=side * side), out=cell_start[1:])
    perm = np.empty((g_count, n), dtype=np.int64)
    goal_distance = np.empty((g_count, n))
    cell_min = np.empty((g_count, side * side))
    _sort_cells(order, cell_start, vertex_distance, perm, goal_distance, cell_min)
    return QueryLayout(
        False, np.zeros((g_count, 0, 7)), np.zeros(g_count, dtype=np.int64), vertex_data,
        meta, cell_start, perm, goal_distance, cell_min,
    )  # fmt: skip


@njit
def _sort_cells(
    order, cell_start, vertex_distance, perm, goal_distance, cell_min
):  # pragma: no cover
    """Fill ``perm``, ``goal_distance``, ``cell_min`` (:class:`QueryLayout`): per goal
    and cell, the cell's vertices (``order[cell_start[c]:cell_start[c + 1]]``) by
    increasing distance (insertion sort, stable)."""
    for g in range(vertex_distance.shape[0]):
        for c in range(cell_start.shape[0] - 1):
            a = cell_start[c]
            b = cell_start[c + 1]
            for j in range(a, b):
                v = order[j]
                d = vertex_distance[g, v]
                k = j
                while k > a and goal_distance[g, k - 1] > d:
                    perm[g, k] = perm[g, k - 1]
                    goal_distance[g, k] = goal_distance[g, k - 1]
                    k -= 1
                perm[g, k] = v
                goal_distance[g, k] = d
            cell_min[g, c] = goal_distance[g, a] if b > a else np.inf
