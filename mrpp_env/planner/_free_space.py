"""Free-space geometry kernels shared by the planners: inflated octagons, blocked points
and segments, projection of points in the inflation zone onto free space."""

from __future__ import annotations

import math

import numpy as np

from mrpp_env._jit import njit
from mrpp_env._segments import intersection_params
from mrpp_env._spatial import BoxGrid, cell_index, row_cells, segment_rows
from mrpp_env.geometry import inflated_polygons

EPS_FREE: float = 1e-9
"""A point is blocked only when it is deeper than this (metres) inside an octagon."""
GRID_MIN_OCTAGONS: int = 64
"""From this many octagons on, the visibility planner culls its segment and point tests
with a uniform grid (:mod:`mrpp_env._spatial`); below it, a one-cell grid, which the
tests read as "every octagon, in the plain loop" (as at the default size before the
grid). Both give the same answers."""
EPS_SEGMENT: float = 1e-7
"""Octagons are shrunk by this (metres) for segment visibility tests (touching is free)."""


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


def _check_query(
    points: np.ndarray, goal_ids: np.ndarray, n_goals: int
) -> tuple[np.ndarray, np.ndarray]:
    """The arguments of a planner's ``distance``: (K, 2) float64 points and (K,) int64
    goal ids in ``[0, n_goals)``, contiguous; ``ValueError`` otherwise."""
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
    goal_ids = np.ascontiguousarray(goal_ids, dtype=np.int64).reshape(-1)
    if goal_ids.shape[0] != points.shape[0]:
        raise ValueError(
            f"points and goal_ids must have the same length, got {points.shape[0]} "
            f"and {goal_ids.shape[0]}"
        )
    if goal_ids.size and (goal_ids.min() < 0 or goal_ids.max() >= n_goals):
        raise ValueError(f"goal_ids must be in [0, {n_goals}), got {goal_ids}")
    return points, goal_ids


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


@njit
def _segment_blocked(ax, ay, bx, by, normals, offsets, bbox, eps):  # pragma: no cover
    """True if segment a-b crosses the interior of an octagon shrunk by ``eps`` (every
    octagon tested: the reference of :func:`_segment_blocked_grid`, and the fine-grid
    reference search's test)."""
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


@njit
def _segment_blocked_grid(
    ax, ay, bx, by, normals, offsets, bbox, eps, gmeta, gstart, gitems
):  # pragma: no cover
    """True if segment a-b crosses the interior of an octagon shrunk by ``eps``, testing
    only the octagons of the grid cells the segment passes through (a
    :class:`~mrpp_env._spatial.BoxGrid`; :mod:`mrpp_env._spatial`), from ``a`` towards
    ``b``: bounding-box and bounding-circle culling, then Cyrus-Beck clipping. The
    cells hold every octagon the segment can cross, so the answer is that of testing
    all; a one-cell grid (``gstart`` of length 2) runs the plain loop of
    :func:`_segment_blocked` instead. The per-octagon test is written out in the loop: a
    call per octagon costs several times the test. (Hot kernels test ``plain`` once and
    call :func:`_segment_blocked` themselves: even this call, with the grid's three
    arrays as arguments, cost a measurable share of a default-size query.)"""
    if gstart.shape[0] == 2:  # (one cell: the plain loop, without the cell bookkeeping)
        return _segment_blocked(ax, ay, bx, by, normals, offsets, bbox, eps)
    xmin = min(ax, bx)
    xmax = max(ax, bx)
    ymin = min(ay, by)
    ymax = max(ay, by)
    dx = bx - ax
    dy = by - ay
    length = math.sqrt(dx * dx + dy * dy)
    nx = int(gmeta[3])
    j_first, j_last, j_step = segment_rows(ay, by, gmeta)
    for j in range(j_first, j_last + j_step, j_step):
        i_first, i_last, i_step = row_cells(ax, ay, bx, by, j, gmeta)
        for i in range(i_first, i_last + i_step, i_step):
            c = j * nx + i
            for p in range(gstart[c], gstart[c + 1]):
                m = gitems[p]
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
                for e in range(normals.shape[1]):
                    nx_ = normals[m, e, 0]
                    ny_ = normals[m, e, 1]
                    num = offsets[m, e] - eps - (nx_ * ax + ny_ * ay)
                    den = nx_ * dx + ny_ * dy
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


@njit
def _point_blocked(x, y, normals, offsets, bbox, eps):  # pragma: no cover
    """True if (x, y) is deeper than ``eps`` inside some octagon (every octagon tested:
    the reference of :func:`_point_blocked_grid`)."""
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


@njit
def _point_blocked_grid(
    x, y, normals, offsets, bbox, eps, gmeta, gstart, gitems
):  # pragma: no cover
    """:func:`_point_blocked` testing only the octagons of the point's cell of the grid
    ``gmeta, gstart, gitems`` (a :class:`~mrpp_env._spatial.BoxGrid`)."""
    if gstart.shape[0] == 2:  # (one cell: the plain loop)
        return _point_blocked(x, y, normals, offsets, bbox, eps)
    inv = 1.0 / gmeta[2]
    nx = int(gmeta[3])
    c = cell_index(y, gmeta[1], inv, int(gmeta[4])) * nx + cell_index(x, gmeta[0], inv, nx)
    for p in range(gstart[c], gstart[c + 1]):
        m = gitems[p]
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


@njit
def _points_blocked(
    points, lo, hi, normals, offsets, bbox, eps, gmeta, gstart, gitems, out
):  # pragma: no cover
    """Fill (K,) bool ``out``: outside the box [lo, hi]² (by more than eps) or strictly in
    an octagon (``gmeta, gstart, gitems``: the octagons' :class:`~mrpp_env._spatial.BoxGrid`)."""
    for k in range(points.shape[0]):
        x = points[k, 0]
        y = points[k, 1]
        if x < lo - eps or x > hi + eps or y < lo - eps or y > hi + eps:
            out[k] = True
        else:
            out[k] = _point_blocked_grid(x, y, normals, offsets, bbox, eps, gmeta, gstart, gitems)


@njit
def _boundary_crossings_kernel(polys, bbox, lo, hi, normals, offsets, eps, out):  # pragma: no cover
    """Free intersection points of octagon edges with each other and with the box sides,
    written to ``out`` (P_cap, 2) as long as it has room; returns their number P."""
    m_count = polys.shape[0]
    cap = out.shape[0]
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
                    t, u = intersection_params(px, py, rx, ry, qx, qy, sx, sy)
                    if t < 0.0 or t > 1.0 or u < 0.0 or u > 1.0:
                        continue
                    x = px + t * rx
                    y = py + t * ry
                    if x < lo - eps or x > hi + eps or y < lo - eps or y > hi + eps:
                        continue
                    if _point_blocked(x, y, normals, offsets, bbox, eps):
                        continue
                    if n < cap:
                        out[n, 0] = x
                        out[n, 1] = y
                    n += 1
    return n


def _boundary_crossings(
    polys: np.ndarray,
    bbox: np.ndarray,
    lo: float,
    hi: float,
    normals: np.ndarray,
    offsets: np.ndarray,
    eps: float,
) -> np.ndarray:
    """Free intersection points of octagon edges with each other and with the box sides.

    These (with the octagon vertices) are the corners of the free space's boundary;
    the projection of a blocked point onto free space may land on one of them.

    Returns:
        (P, 2) float64 points.
    """
    out = np.empty((max(64, 8 * len(polys)), 2))
    n = _boundary_crossings_kernel(polys, bbox, lo, hi, normals, offsets, eps, out)
    if n > len(out):  # rare: many overlaps; the second pass has room for all
        out = np.empty((n, 2))
        n = _boundary_crossings_kernel(polys, bbox, lo, hi, normals, offsets, eps, out)
    return out[:n].copy()


def _points_blocked_array(
    points: np.ndarray,
    lo: float,
    hi: float,
    normals: np.ndarray,
    offsets: np.ndarray,
    bbox: np.ndarray,
    eps: float,
    grid: BoxGrid,
) -> np.ndarray:
    """(K,) bool of :func:`_points_blocked` for (K, 2) points."""
    out = np.zeros(len(points), dtype=np.bool_)
    _points_blocked(points, lo, hi, normals, offsets, bbox, eps, *grid, out)
    return out


@njit
def _project_free(
    qx, qy, lo, hi, polys, normals, offsets, bbox, crossings, eps, gmeta, gstart, gitems
):  # pragma: no cover
    """Nearest free point to q: ``(x, y, distance)``; distance 0 if q is free, inf if none
    (``gmeta, gstart, gitems``: the octagons' :class:`~mrpp_env._spatial.BoxGrid`)."""
    plain = gstart.shape[0] == 2
    cx = min(max(qx, lo), hi)
    cy = min(max(qy, lo), hi)
    if not (
        _point_blocked(cx, cy, normals, offsets, bbox, eps)
        if plain
        else _point_blocked_grid(cx, cy, normals, offsets, bbox, eps, gmeta, gstart, gitems)
    ):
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
            if (
                _point_blocked(px, py, normals, offsets, bbox, eps)
                if plain
                else _point_blocked_grid(px, py, normals, offsets, bbox, eps, gmeta, gstart, gitems)
            ):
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
        if d < best and not (
            _point_blocked(px, py, normals, offsets, bbox, eps)
            if plain
            else _point_blocked_grid(px, py, normals, offsets, bbox, eps, gmeta, gstart, gitems)
        ):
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


@njit
def _project_points_kernel(
    points, lo, hi, polys, normals, offsets, bbox, crossings, eps, gmeta, gstart, gitems, proj, dist
):  # pragma: no cover
    """Vectorised :func:`_project_free` into ``proj`` (K, 2) and ``dist`` (K,)."""
    k_count = points.shape[0]
    for k in range(k_count):
        x, y, d = _project_free(
            points[k, 0], points[k, 1], lo, hi, polys, normals, offsets, bbox, crossings, eps,
            gmeta, gstart, gitems,
        )  # fmt: skip
        proj[k, 0] = x
        proj[k, 1] = y
        dist[k] = d


def _project_points(
    points: np.ndarray,
    lo: float,
    hi: float,
    polys: np.ndarray,
    normals: np.ndarray,
    offsets: np.ndarray,
    bbox: np.ndarray,
    crossings: np.ndarray,
    eps: float,
    grid: BoxGrid,
) -> tuple[np.ndarray, np.ndarray]:
    """(K, 2) points -> (K, 2) nearest free points and (K,) projection distances."""
    proj = np.empty((len(points), 2))
    dist = np.empty(len(points))
    _project_points_kernel(
        points, lo, hi, polys, normals, offsets, bbox, crossings, eps, *grid, proj, dist
    )
    return proj, dist
