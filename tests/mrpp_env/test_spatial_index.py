"""The scaling kernels against their all-pairs references, bit for bit: the uniform grid
(mrpp_env._spatial) in the planner's segment/point tests, the heap Dijkstra on the
compressed tangent edges, the best-first query, and the lidar / line-of-sight culling.

Small random worlds (dense enough that every code path runs), each check exact
(``array_equal``), since the fast kernels must not change a single distance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrpp_env._spatial import box_grid
from mrpp_env.geometry import obstacle_segments, wall_segments
from mrpp_env.lidar import _segment_grid, lidar_scan, lidar_scan_reference, line_of_sight
from mrpp_env.planner import VisibilityGraphPlanner
from mrpp_env.planner._free_space import (
    EPS_FREE,
    EPS_SEGMENT,
    _octagon_data,
    _point_blocked,
    _point_blocked_grid,
    _segment_blocked,
    _segment_blocked_grid,
)
from mrpp_env.planner._heap import heap_build, heap_drop, heap_push

INFLATION = 0.3


@pytest.fixture(params=["grid", "no grid"])
def octagon_grid(request, monkeypatch) -> str:
    """Run a planner test with the octagon grid forced on, then off."""
    from mrpp_env.planner import _free_space

    monkeypatch.setattr(_free_space, "GRID_MIN_OCTAGONS", 0 if request.param == "grid" else 10**9)
    return request.param


@pytest.fixture(params=["scan", "cells"])
def query_layout(request, monkeypatch) -> str:
    """Run a query test with the sorted-scan layout forced, then the cell layout."""
    from mrpp_env.planner import _graph_query

    monkeypatch.setattr(
        _graph_query, "QUERY_CELLS_MIN_VERTICES", 10**9 if request.param == "scan" else 0
    )
    return request.param


def _obstacles(rng: np.random.Generator, count: int, side: float, angles: str) -> np.ndarray:
    if angles == "simple":
        angle = rng.choice([0.0, math.pi / 2, math.pi], size=count)
    else:
        angle = rng.uniform(0.0, 2 * math.pi, size=count)
    return np.column_stack(
        [
            rng.uniform(0.0, side, size=(count, 2)),
            rng.choice([1.0, 2.0, 3.0], size=count),
            np.full(count, 0.5),
            angle,
        ]
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("angles", ["simple", "complex"])
def test_grid_segment_and_point_tests_equal_the_full_scan(seed: int, angles: str) -> None:
    rng = np.random.default_rng(seed)
    side = 12.0
    obstacles = _obstacles(rng, 24, side, angles)
    polys, normals, offsets, bbox = _octagon_data(obstacles, INFLATION)
    grid = box_grid(bbox[:, :4])
    assert len(grid.start) > 2  # several cells (one cell is the plain loop itself)
    corners = polys.reshape(-1, 2)
    # Random segments (some leave the arena), corner-to-corner segments (touching
    # octagon edges), axis-aligned and zero-length ones.
    a = np.concatenate(
        [rng.uniform(-2, side + 2, (400, 2)), corners[rng.integers(0, len(corners), 400)]]
    )
    b = np.concatenate(
        [rng.uniform(-2, side + 2, (400, 2)), corners[rng.integers(0, len(corners), 400)]]
    )
    b[:50, 1] = a[:50, 1]
    b[50:100, 0] = a[50:100, 0]
    b[100:110] = a[100:110]
    for eps in (EPS_SEGMENT, 0.0):
        full = [_segment_blocked(*p, *q, normals, offsets, bbox, eps) for p, q in zip(a, b)]
        fast = [
            _segment_blocked_grid(*p, *q, normals, offsets, bbox, eps, *grid) for p, q in zip(a, b)
        ]
        assert full == fast
        assert 0.2 < np.mean(full) < 0.95  # both outcomes are exercised
    pts = np.concatenate([a, corners, corners + 1e-9, corners - 1e-9])
    full = [_point_blocked(x, y, normals, offsets, bbox, EPS_FREE) for x, y in pts]
    fast = [_point_blocked_grid(x, y, normals, offsets, bbox, EPS_FREE, *grid) for x, y in pts]
    assert full == fast and any(full)


def test_box_grid_lists_each_box_in_the_cells_it_overlaps() -> None:
    rng = np.random.default_rng(5)
    lo = rng.uniform(0, 10, (30, 2))
    boxes = np.concatenate([lo, lo + rng.uniform(0.1, 3, (30, 2))], axis=1)
    grid = box_grid(boxes, cell=1.0)
    ox, oy, cell, nx, ny = grid.meta
    assert grid.start[-1] == len(grid.items)
    for c in range(int(nx * ny)):
        i, j = c % int(nx), c // int(nx)
        x0, y0 = ox + i * cell, oy + j * cell
        overlap = (
            (boxes[:, 0] <= x0 + cell)
            & (boxes[:, 2] >= x0)
            & (boxes[:, 1] <= y0 + cell)
            & (boxes[:, 3] >= y0)
        )
        listed = set(grid.items[grid.start[c] : grid.start[c + 1]].tolist())
        assert set(np.flatnonzero(overlap).tolist()) <= listed
    empty = box_grid(np.zeros((0, 4)))
    assert len(empty.items) == 0 and empty.start.tolist() == [0, 0]


def test_heap_push_and_drop_pop_in_order() -> None:
    rng = np.random.default_rng(0)
    values = rng.uniform(size=200)
    key, node = np.empty(200), np.empty(200, dtype=np.int64)
    size = 0
    for i, v in enumerate(values):
        size = heap_push(key, node, size, i, v)
    popped = []
    while size:
        popped.append(node[0])
        size = heap_drop(key, node, size)
    assert np.array_equal(values[popped], np.sort(values))
    key[:] = values
    node[:] = np.arange(200)
    heap_build(key, node, 200)  # bottom-up, then the same pops
    size, popped = 200, []
    while size:
        popped.append(node[0])
        size = heap_drop(key, node, size)
    assert np.array_equal(values[popped], np.sort(values))


def _tangent_test(planner: VisibilityGraphPlanner):
    """``tangent(p, q, at)``: is the segment ``p``-``q`` tangent to vertex ``at``'s
    octagon at it (both polygon neighbours on one side, tolerance 1e-12 × length)?"""
    verts = planner.vertices
    polys = planner.polygons
    flat = polys.reshape(-1, 2)
    prev_all = np.roll(polys, 1, axis=1).reshape(-1, 2)
    next_all = np.roll(polys, -1, axis=1).reshape(-1, 2)
    index = {tuple(p): k for k, p in enumerate(flat)}
    prev_v = np.array([prev_all[index[tuple(p)]] for p in verts]).reshape(-1, 2)
    next_v = np.array([next_all[index[tuple(p)]] for p in verts]).reshape(-1, 2)

    def tangent(p, q, at):
        d = q - p
        length = float(np.hypot(d[0], d[1]))
        tol = 1e-12 * length
        pv, nv = prev_v[at] - verts[at], next_v[at] - verts[at]
        s1 = d[0] * pv[1] - d[1] * pv[0]
        s2 = d[0] * nv[1] - d[1] * nv[0]
        return not ((s1 > tol and s2 < -tol) or (s1 < -tol and s2 > tol))

    return tangent


def _reference_graph(planner: VisibilityGraphPlanner, normals, offsets, bbox) -> np.ndarray:
    """The former dense construction: (V, V) tangent visibility edge lengths."""
    verts = planner.vertices
    n = len(verts)
    tangent = _tangent_test(planner)
    w = np.full((n, n), np.inf)
    np.fill_diagonal(w, 0.0)
    for u in range(n):
        for v in range(u + 1, n):
            d = verts[v] - verts[u]
            length = float(np.hypot(d[0], d[1]))
            if length < 1e-12:
                w[u, v] = w[v, u] = 0.0
                continue
            if not (tangent(verts[u], verts[v], u) and tangent(verts[u], verts[v], v)):
                continue
            if _segment_blocked(*verts[u], *verts[v], normals, offsets, bbox, EPS_SEGMENT):
                continue
            w[u, v] = w[v, u] = length
    return w


def _reference_dijkstra(planner: VisibilityGraphPlanner, w, normals, offsets, bbox) -> np.ndarray:
    """A dense O(V²) Dijkstra from every goal, seeded at the visible vertices tangent
    from the goal."""
    verts = planner.vertices
    n = len(verts)
    tangent = _tangent_test(planner)
    out = np.full((len(planner.goals), n), np.inf)
    for g, (gx, gy) in enumerate(planner.projected_goals):
        if not math.isfinite(planner.goal_offset[g]):
            continue
        dist = out[g]
        for v in range(n):
            if tangent(np.array([gx, gy]), verts[v], v) and not _segment_blocked(
                gx, gy, *verts[v], normals, offsets, bbox, EPS_SEGMENT
            ):
                dist[v] = float(np.hypot(verts[v, 0] - gx, verts[v, 1] - gy))
        done = np.zeros(n, dtype=bool)
        for _ in range(n):
            cand = np.where(done, np.inf, dist)
            u = int(np.argmin(cand))
            if not math.isfinite(cand[u]):
                break
            done[u] = True
            best = dist[u]
            nd = best + w[u]
            upd = ~done & (nd < dist)
            dist[upd] = nd[upd]
    return out


@pytest.mark.parametrize("seed", [0, 1])
def test_sparse_graph_and_heap_dijkstra_equal_the_dense_reference(
    seed: int, octagon_grid: str
) -> None:
    rng = np.random.default_rng(seed)
    side = 10.0
    obstacles = _obstacles(rng, 14, side, "complex")
    goals = rng.uniform(0.5, side - 0.5, size=(4, 2))
    planner = VisibilityGraphPlanner.build(obstacles, goals, side, INFLATION)
    assert (planner.grid.meta[3] * planner.grid.meta[4] > 1) == (octagon_grid == "grid")
    _, normals, offsets, bbox = _octagon_data(obstacles, INFLATION)
    w = _reference_graph(planner, normals, offsets, bbox)
    assert np.array_equal(planner.edge_length, w)
    assert np.isfinite(w).sum() > 3 * len(w)
    ref = _reference_dijkstra(planner, w, normals, offsets, bbox)
    assert np.array_equal(planner.vertex_distance, ref)
    assert np.isfinite(ref).mean() > 0.5


def _reference_query(
    planner: VisibilityGraphPlanner, q: np.ndarray, g: int, normals, offsets, bbox
) -> float:
    """The answer's definition: ``|q - g|`` if visible, else the least ``|q - v| + D_g(v)``
    over the visible vertices tangent from ``q`` (every vertex scanned), plus the goal's
    projection offset (``q`` must be free)."""
    gx, gy = planner.projected_goals[g]
    if not _segment_blocked(q[0], q[1], gx, gy, normals, offsets, bbox, EPS_SEGMENT):
        # np.hypot is the C library's, as in the kernel (CPython's math.hypot rounds
        # differently in the last bit).
        return float(np.hypot(gx - q[0], gy - q[1])) + planner.goal_offset[g]
    data = planner.query_layout.vertex_data  # (V, 6) [x, y, prev, next] in vertex order
    best = math.inf
    for j in range(len(data)):
        dv = planner.vertex_distance[g, j]
        if not math.isfinite(dv):
            continue
        vx, vy, px, py, nx_, ny_ = data[j]
        dx, dy = vx - q[0], vy - q[1]
        s1 = dx * (py - vy) - dy * (px - vx)
        s2 = dx * (ny_ - vy) - dy * (nx_ - vx)
        if s1 * s2 < 0.0:
            tol = 1e-9 * (abs(dx) + abs(dy))
            if (s1 > tol and s2 < -tol) or (s1 < -tol and s2 > tol):
                continue
        bound = math.sqrt(dx * dx + dy * dy) + dv
        if bound < best and not _segment_blocked(
            q[0], q[1], vx, vy, normals, offsets, bbox, EPS_SEGMENT
        ):
            best = bound
    return best + planner.goal_offset[g]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_best_first_query_equals_the_full_scan(
    seed: int, octagon_grid: str, query_layout: str
) -> None:
    rng = np.random.default_rng(seed)
    side = 16.0
    obstacles = _obstacles(rng, 40, side, "simple" if seed % 2 else "complex")
    goals = rng.uniform(0.5, side - 0.5, size=(5, 2))
    planner = VisibilityGraphPlanner.build(obstacles, goals, side, INFLATION)
    assert planner.query_layout.scan == (query_layout == "scan")
    if query_layout == "cells":
        assert planner.query_layout.cell_min.shape[1] > 1
    _, normals, offsets, bbox = _octagon_data(obstacles, INFLATION)
    points = rng.uniform(INFLATION, side - INFLATION, size=(600, 2))
    points = points[
        [not _point_blocked(x, y, normals, offsets, bbox, EPS_FREE) for x, y in points]
    ][:150]
    ids = rng.integers(0, len(goals), size=len(points))
    ref = np.array(
        [_reference_query(planner, q, g, normals, offsets, bbox) for q, g in zip(points, ids)]
    )
    assert np.array_equal(planner.distance(points, ids), ref)
    # Consecutive queries of one goal (the expert's 9 moves) use the previous answer
    # as a bound: still the same distances.
    order = np.argsort(ids, kind="stable")
    assert np.array_equal(planner.distance(points[order], ids[order]), ref[order])
    near = np.repeat(points[:20], 9, axis=0) + rng.normal(0, 0.2, (180, 2))
    near_ids = np.repeat(ids[:20], 9)
    free = np.array([not _point_blocked(x, y, normals, offsets, bbox, EPS_FREE) for x, y in near])
    near = np.clip(near[free], INFLATION, side - INFLATION)
    near_ids = near_ids[free]
    ref_near = [
        _reference_query(planner, q, g, normals, offsets, bbox) for q, g in zip(near, near_ids)
    ]
    assert np.array_equal(planner.distance(near, near_ids), np.array(ref_near))
    assert (
        np.mean(np.isfinite(ref)) > 0.5
        and np.mean(ref > np.hypot(*(points - goals[ids]).T) + 1e-6) > 0.2
    )


def test_query_layout_switches_at_the_vertex_count() -> None:
    from mrpp_env.planner import _graph_query

    rng = np.random.default_rng(0)
    obstacles = _obstacles(rng, 12, 10.0, "complex")
    planner = VisibilityGraphPlanner.build(obstacles, rng.uniform(1, 9, (3, 2)), 10.0, INFLATION)
    n = len(planner.vertices)
    assert n < _graph_query.QUERY_CELLS_MIN_VERTICES and planner.query_layout.scan
    args = (planner.vertices, planner.query_layout.vertex_data[:, 2:], planner.vertex_distance)
    layout = _graph_query._query_layout(*args)
    assert layout.scan and layout.perm.shape == (3, 0)
    assert layout.goal_vertices.shape == (3, n, 7)
    cells = _graph_query._query_layout(*args, scan=False)
    assert not cells.scan and cells.perm.shape == (3, n) and cells.goal_vertices.shape[1] == 0


@pytest.mark.parametrize("angles", ["simple", "complex"])
@pytest.mark.parametrize("count", [70, 20])  # 284 segments (default: grid), 84 (no grid)
def test_lidar_and_line_of_sight_grid_equal_the_full_scan(angles: str, count: int) -> None:
    rng = np.random.default_rng(3)
    side = 20.0
    obstacles = _obstacles(rng, count, side, angles)
    segments = np.concatenate([obstacle_segments(obstacles), wall_segments(side)])
    discs = rng.uniform(0.3, side - 0.3, size=(12, 2))
    ids = np.arange(12)
    assert len(_segment_grid(segments, True).start) > 2  # the grid path has several cells
    for rays in (90, 361):
        full = lidar_scan(ids, discs, 0.2, segments, rays, 5.0, use_grid=False)
        fast = lidar_scan(ids, discs, 0.2, segments, rays, 5.0, use_grid=True)
        assert np.array_equal(full, fast)
        assert np.allclose(
            fast, lidar_scan_reference(ids, discs, 0.2, segments, rays, 5.0), atol=1e-6
        )
        assert np.array_equal(lidar_scan(ids, discs, 0.2, segments, rays, 5.0), fast)  # default
    occ = obstacle_segments(obstacles)
    pi, pj = rng.integers(0, 12, 300), rng.integers(0, 12, 300)
    full = line_of_sight(discs, pi, pj, occ, use_grid=False)
    assert np.array_equal(full, line_of_sight(discs, pi, pj, occ, use_grid=True))
    assert np.array_equal(full, line_of_sight(discs, pi, pj, occ))  # default
    assert 0.05 < full.mean() < 0.95


def test_segment_grid_cache_never_serves_other_segments() -> None:
    rng = np.random.default_rng(4)
    segments = np.concatenate(
        [obstacle_segments(_obstacles(rng, 70, 20.0, "complex")), wall_segments(20.0)]
    )
    discs = rng.uniform(0.3, 19.7, size=(6, 2))
    ids = np.arange(6)
    lidar_scan(ids, discs, 0.2, segments, 90, 5.0)  # caches the grid of ``segments``
    moved = segments.copy()
    moved[:, [0, 2]] = 20.0 - moved[:, [0, 2]]  # same shape, mirrored world
    got = lidar_scan(ids, discs, 0.2, moved, 90, 5.0)
    assert np.array_equal(got, lidar_scan(ids, discs, 0.2, moved, 90, 5.0, use_grid=False))
    assert np.allclose(got, lidar_scan_reference(ids, discs, 0.2, moved, 90, 5.0), atol=1e-6)
