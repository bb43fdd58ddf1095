"""2-D lidar: a compiled (numba) scan with angular culling, and a plain-numpy reference.

Ray ``k`` of ``n_rays`` leaves the robot centre at angle ``2·pi·k / n_rays``
counter-clockwise from +x (world frame) and returns the distance in metres to the first
hit among

* static segments — obstacle rectangle edges and the four arena walls, and
* discs — the other robots (live and parked), radius ``disc_radius``;

``max_range`` where nothing is hit within range. A robot never sees its own disc, and a
disc that contains the sensor origin is ignored (robots never overlap by more than the
physics tolerance, so this only matters for degenerate input).

The compiled kernel avoids the naive rays × primitives loop: each primitive within range
is projected to the angular interval it covers as seen from the sensor, and only the rays
inside that interval (padded by one ray on each side) are intersected with it. The cost
is therefore proportional to the angular depth complexity of the scene (a few primitives
per ray), not to the number of primitives. The reference implementation intersects every
ray with every primitive in vectorised numpy; the two agree to float64 rounding (the
tests check 1e-6 m).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from mrpp_env._jit import njit
from mrpp_env._segments import intersection_params
from mrpp_env._spatial import PAD, BoxGrid, box_grid, cell_index, row_cells, segment_rows

_TWO_PI = 2.0 * math.pi


@functools.lru_cache(maxsize=16)
def ray_directions(n_rays: int) -> tuple[np.ndarray, np.ndarray]:
    """(cos, sin) of the ``n_rays`` ray angles, each (n_rays,) float64, read-only (cached:
    every scan and every map raster of a step needs them)."""
    angles = np.arange(n_rays, dtype=np.float64) * (_TWO_PI / n_rays)
    cos_t, sin_t = np.cos(angles), np.sin(angles)
    cos_t.flags.writeable = sin_t.flags.writeable = False
    return cos_t, sin_t


@njit
def _segment_hit(ox, oy, dx, dy, x0, y0, ex, ey):
    """Distance along ray (o, d) to segment p + u·e, u ∈ [0, 1]; inf when missed."""
    t, u = intersection_params(ox, oy, dx, dy, x0, y0, ex, ey)
    if t >= 0.0 and u >= 0.0 and u <= 1.0:
        return t
    return np.inf


@njit
def _disc_hit(ox, oy, dx, dy, cx, cy, radius):
    """Distance along ray (o, d) to the near side of a disc; inf when missed."""
    wx = cx - ox
    wy = cy - oy
    b = wx * dx + wy * dy
    if b <= 0.0:
        return np.inf
    perp2 = wx * wx + wy * wy - b * b
    r2 = radius * radius
    if perp2 > r2:
        return np.inf
    return b - math.sqrt(r2 - perp2)


@njit
def _point_segment_distance(px, py, x0, y0, x1, y1):
    ex = x1 - x0
    ey = y1 - y0
    ll = ex * ex + ey * ey
    u = 0.0
    if ll > 0.0:
        u = ((px - x0) * ex + (py - y0) * ey) / ll
        u = min(1.0, max(0.0, u))
    qx = x0 + u * ex - px
    qy = y0 + u * ey - py
    return math.sqrt(qx * qx + qy * qy)


@njit
def _scan_segment(ox, oy, x0, y0, x1, y1, cos_t, sin_t, step, out, row):  # pragma: no cover
    """Lower ``out[row]`` to the hits of the rays from (ox, oy) on segment (x0, y0)-(x1, y1),
    trying only the rays within the segment's angular span (plus one each side)."""
    n_rays = cos_t.shape[0]
    a0 = math.atan2(y0 - oy, x0 - ox)
    a1 = math.atan2(y1 - oy, x1 - ox)
    span = a1 - a0
    if span > math.pi:
        span -= _TWO_PI
    elif span < -math.pi:
        span += _TWO_PI
    start = a0
    if span < 0.0:
        start = a1
        span = -span
    k_lo = int(math.floor(start / step)) - 1
    k_hi = int(math.ceil((start + span) / step)) + 1
    ex = x1 - x0
    ey = y1 - y0
    for kk in range(k_lo, k_hi + 1):
        k = kk % n_rays
        t = _segment_hit(ox, oy, cos_t[k], sin_t[k], x0, y0, ex, ey)
        if t < out[row, k]:
            out[row, k] = t


@njit
def _scan_kernel(
    origin_ids, discs, disc_radius, segments, cos_t, sin_t, max_range, gmeta, gstart, gitems,
    stamp, out,
):  # fmt: skip
    """Fill ``out`` (K, R). Only the segments of the cells of the grid ``gmeta, gstart,
    gitems`` (a :class:`~mrpp_env._spatial.BoxGrid` of the segments' boxes) within
    ``max_range`` of the sensor are looked at, each once (``stamp`` (S,) int64, -1 on
    entry, marks them); a one-cell grid (``gstart`` of length 2, e.g. :data:`_ONE_CELL`)
    means every segment in order, without the cell bookkeeping (``gitems`` and
    ``stamp`` unused), in a loop of its own: the cell bookkeeping in the same loop cost
    7-10 % of a default-size scan. A ray's range is the least of its hits whatever the
    order, so any grid gives the same ranges."""
    n_rays = cos_t.shape[0]
    step = _TWO_PI / n_rays
    plain = gstart.shape[0] == 2
    inv = 1.0 / gmeta[2]
    nx = int(gmeta[3])
    ny = int(gmeta[4])
    for row in range(origin_ids.shape[0]):
        me = origin_ids[row]
        ox = discs[me, 0]
        oy = discs[me, 1]
        for k in range(n_rays):
            out[row, k] = max_range
        if plain:
            for s in range(segments.shape[0]):
                x0 = segments[s, 0]
                y0 = segments[s, 1]
                x1 = segments[s, 2]
                y1 = segments[s, 3]
                if _point_segment_distance(ox, oy, x0, y0, x1, y1) <= max_range:
                    _scan_segment(ox, oy, x0, y0, x1, y1, cos_t, sin_t, step, out, row)
        else:
            i0 = cell_index(ox - max_range - PAD, gmeta[0], inv, nx)
            i1 = cell_index(ox + max_range + PAD, gmeta[0], inv, nx)
            j0 = cell_index(oy - max_range - PAD, gmeta[1], inv, ny)
            j1 = cell_index(oy + max_range + PAD, gmeta[1], inv, ny)
            for cj in range(j0, j1 + 1):
                for ci in range(i0, i1 + 1):
                    c = cj * nx + ci
                    for p in range(gstart[c], gstart[c + 1]):
                        s = gitems[p]
                        if stamp[s] == row:
                            continue
                        stamp[s] = row
                        x0 = segments[s, 0]
                        y0 = segments[s, 1]
                        x1 = segments[s, 2]
                        y1 = segments[s, 3]
                        if _point_segment_distance(ox, oy, x0, y0, x1, y1) <= max_range:
                            _scan_segment(ox, oy, x0, y0, x1, y1, cos_t, sin_t, step, out, row)
        for j in range(discs.shape[0]):
            if j == me:
                continue
            wx = discs[j, 0] - ox
            wy = discs[j, 1] - oy
            dist = math.sqrt(wx * wx + wy * wy)
            if dist <= disc_radius or dist - disc_radius > max_range:
                continue
            centre = math.atan2(wy, wx)
            half = math.asin(disc_radius / dist)
            k_lo = int(math.floor((centre - half) / step)) - 1
            k_hi = int(math.ceil((centre + half) / step)) + 1
            for kk in range(k_lo, k_hi + 1):
                k = kk % n_rays
                t = _disc_hit(ox, oy, cos_t[k], sin_t[k], discs[j, 0], discs[j, 1], disc_radius)
                if t < out[row, k]:
                    out[row, k] = t


GRID_MIN_SEGMENTS: int = 256
"""From this many static segments on, scans and line-of-sight tests cull them with a
uniform grid (:mod:`mrpp_env._spatial`); below it, testing all is as fast. Both paths
give the same result."""


_GRID_CACHE: list[tuple[np.ndarray, BoxGrid]] = []
"""The last grid built, with a copy of its segments: an env scans and tests sight lines
against the same segments every step, and building a grid costs more than a small scan."""


_ONE_CELL = BoxGrid(
    np.array([0.0, 0.0, 1.0, 1.0, 1.0]), np.zeros(2, dtype=np.int64), np.zeros(0, dtype=np.int64)
)
"""The one-cell grid the kernels read as "every segment, in order" (nothing to build)."""
_NO_STAMP = np.zeros(0, dtype=np.int64)
"""The scan's ``stamp`` with :data:`_ONE_CELL` (never read or written)."""


def _segment_grid(segments: np.ndarray, use_grid: bool | None) -> BoxGrid:
    """The grid of ``segments`` (S, 4) by their boxes, or :data:`_ONE_CELL` when
    ``use_grid`` is False, or ``None`` and there are fewer than :data:`GRID_MIN_SEGMENTS`.
    The last grids are reused when the segments are equal (compared exactly)."""
    if use_grid is None:
        use_grid = len(segments) >= GRID_MIN_SEGMENTS
    if not use_grid:
        return _ONE_CELL
    for cached, grid in _GRID_CACHE:
        if cached.shape == segments.shape and np.array_equal(cached, segments):
            return grid
    boxes = np.concatenate(
        [
            np.minimum(segments[:, :2], segments[:, 2:]),
            np.maximum(segments[:, :2], segments[:, 2:]),
        ],
        axis=1,
    )
    grid = box_grid(boxes)
    _GRID_CACHE[:] = [(segments.copy(), grid)] + _GRID_CACHE[:1]
    return grid


def lidar_scan(
    origin_ids: np.ndarray,
    discs: np.ndarray,
    disc_radius: float,
    segments: np.ndarray,
    n_rays: int,
    max_range: float,
    use_grid: bool | None = None,
) -> np.ndarray:
    """Compiled lidar scan for several robots at once.

    Args:
        origin_ids: (K,) int indices into ``discs`` of the robots that scan.
        discs: (N, 2) float64 centres of all robots (the sensors and the obstacles).
        disc_radius: robot radius in metres.
        segments: (S, 4) float64 static segments ``[x0, y0, x1, y1]`` (obstacle edges,
            walls), e.g. from :func:`mrpp_env.geometry.obstacle_segments`.
        n_rays: rays per scan.
        max_range: maximum range in metres.
        use_grid: cull the segments with a uniform grid (``None``: from
            :data:`GRID_MIN_SEGMENTS` segments on); the ranges are the same either way.

    Returns:
        (K, n_rays) float64 ranges in metres, ``max_range`` where nothing is hit.
    """
    cos_t, sin_t = ray_directions(n_rays)
    out = np.empty((len(origin_ids), n_rays), dtype=np.float64)
    segments = np.ascontiguousarray(segments, dtype=np.float64).reshape(-1, 4)
    grid = _segment_grid(segments, use_grid)
    _scan_kernel(
        np.ascontiguousarray(origin_ids, dtype=np.int64),
        np.ascontiguousarray(discs, dtype=np.float64),
        float(disc_radius),
        segments,
        cos_t,
        sin_t,
        float(max_range),
        *grid,
        _NO_STAMP if grid is _ONE_CELL else np.full(len(segments), -1, dtype=np.int64),
        out,
    )
    return out


def lidar_scan_reference(
    origin_ids: np.ndarray,
    discs: np.ndarray,
    disc_radius: float,
    segments: np.ndarray,
    n_rays: int,
    max_range: float,
) -> np.ndarray:
    """Plain-numpy lidar: every ray against every primitive (same contract as
    :func:`lidar_scan`; slow, for tests)."""
    origin_ids = np.asarray(origin_ids, dtype=np.int64)
    discs = np.asarray(discs, dtype=np.float64).reshape(-1, 2)
    segments = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    cos_t, sin_t = ray_directions(n_rays)
    out = np.full((len(origin_ids), n_rays), float(max_range))
    with np.errstate(divide="ignore", invalid="ignore"):
        for row, me in enumerate(origin_ids):
            o = discs[me]
            # Segments: (R, S) intersection parameters.
            p = segments[:, :2] - o
            e = segments[:, 2:] - segments[:, :2]
            denom = cos_t[:, None] * e[None, :, 1] - sin_t[:, None] * e[None, :, 0]
            t = (p[None, :, 0] * e[None, :, 1] - p[None, :, 1] * e[None, :, 0]) / denom
            u = (p[None, :, 0] * sin_t[:, None] - p[None, :, 1] * cos_t[:, None]) / denom
            ok = (np.abs(denom) >= 1e-15) & (t >= 0) & (u >= 0) & (u <= 1)
            hit = np.where(ok, t, np.inf).min(axis=1, initial=np.inf)
            # Discs of the other robots.
            others = np.delete(discs, me, axis=0) - o
            dist = np.hypot(others[:, 0], others[:, 1])
            others = others[dist > disc_radius]
            b = cos_t[:, None] * others[None, :, 0] + sin_t[:, None] * others[None, :, 1]
            perp2 = (others**2).sum(axis=1)[None, :] - b**2
            ok = (b > 0) & (perp2 <= disc_radius**2)
            t_disc = b - np.sqrt(np.maximum(disc_radius**2 - perp2, 0.0))
            hit = np.minimum(hit, np.where(ok, t_disc, np.inf).min(axis=1, initial=np.inf))
            out[row] = np.minimum(out[row], hit)
    return out


@njit
def _crosses(ax, ay, bx, by, x0, y0, x1, y1):  # pragma: no cover
    """True if segment a-b meets segment (x0, y0)-(x1, y1) (boxes first)."""
    if max(x0, x1) < min(ax, bx) or min(x0, x1) > max(ax, bx):
        return False
    if max(y0, y1) < min(ay, by) or min(y0, y1) > max(ay, by):
        return False
    t, u = intersection_params(ax, ay, bx - ax, by - ay, x0, y0, x1 - x0, y1 - y0)
    return t >= 0.0 and t <= 1.0 and u >= 0.0 and u <= 1.0


@njit
def _line_of_sight_kernel(points, pair_i, pair_j, segments, gmeta, gstart, gitems, out):
    """Fill ``out`` (P,) bool: only the segments of the cells of the grid along each sight
    line are tested (:func:`mrpp_env._spatial.row_cells`); a one-cell grid (``gstart`` of
    length 2, e.g. :data:`_ONE_CELL`) means every segment in order, in a loop of its own
    (the cell bookkeeping made it twice as slow at the default size). A line is clear
    when no segment crosses it, the same with any grid."""
    nx = int(gmeta[3])
    plain = gstart.shape[0] == 2
    for p in range(pair_i.shape[0]):
        ax = points[pair_i[p], 0]
        ay = points[pair_i[p], 1]
        bx = points[pair_j[p], 0]
        by = points[pair_j[p], 1]
        clear = True
        if plain:
            for s in range(segments.shape[0]):
                if _crosses(
                    ax, ay, bx, by, segments[s, 0], segments[s, 1], segments[s, 2], segments[s, 3]
                ):
                    clear = False
                    break
            out[p] = clear
            continue
        j_first, j_last, j_step = segment_rows(ay, by, gmeta)
        for j in range(j_first, j_last + j_step, j_step):
            i_first, i_last, i_step = row_cells(ax, ay, bx, by, j, gmeta)
            for i in range(i_first, i_last + i_step, i_step):
                c = j * nx + i
                for q in range(gstart[c], gstart[c + 1]):
                    s = gitems[q]
                    if _crosses(
                        ax,
                        ay,
                        bx,
                        by,
                        segments[s, 0],
                        segments[s, 1],
                        segments[s, 2],
                        segments[s, 3],
                    ):
                        clear = False
                        break
                if not clear:
                    break
            if not clear:
                break
        out[p] = clear


def line_of_sight(
    points: np.ndarray,
    pair_i: np.ndarray,
    pair_j: np.ndarray,
    segments: np.ndarray,
    use_grid: bool | None = None,
) -> np.ndarray:
    """Whether the straight segment ``points[i] → points[j]`` crosses no static segment.

    Args:
        points: (N, 2) float64 positions.
        pair_i, pair_j: (P,) int indices of the pairs to test.
        segments: (S, 4) occluding segments (obstacle edges; walls never occlude
            two points inside the arena).
        use_grid: cull the segments with a uniform grid (``None``: from
            :data:`GRID_MIN_SEGMENTS` segments on); the answer is the same either way.

    Returns:
        (P,) bool, True where the line of sight is clear.
    """
    out = np.empty(len(pair_i), dtype=np.bool_)
    segments = np.ascontiguousarray(segments, dtype=np.float64).reshape(-1, 4)
    _line_of_sight_kernel(
        np.ascontiguousarray(points, dtype=np.float64),
        np.ascontiguousarray(pair_i, dtype=np.int64),
        np.ascontiguousarray(pair_j, dtype=np.int64),
        segments,
        *_segment_grid(segments, use_grid),
        out,
    )
    return out
