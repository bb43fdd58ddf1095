"""A uniform grid of axis-aligned boxes (numba), the spatial index of the planner's
octagons and of the lidar's segments.

Each box ``[xmin, ymin, xmax, ymax]`` is registered in every cell its box widened by
:data:`PAD` overlaps, in compressed-row form: the items of cell ``c = j·nx + i`` (column
``i`` along x, row ``j`` along y) are ``items[start[c]:start[c + 1]]``, in increasing
box order. A query visits the cells that may hold a box it could touch and then runs
the caller's exact test on those boxes only, so the index never changes a result, only
how many boxes are tested:

* :func:`segment_rows` / :func:`row_cells` give the cells a segment passes through
  (each row's x-range of the segment, widened by ``PAD``), from its first end to its
  second (so a test that stops at the first hit stops early);
* :func:`cell_index` of a point gives the one cell holding every box that contains it.

Why the visited cells are a superset: ``floor((v - origin) / cell)`` is monotone in
``v`` in floating point, so a point of a box lies in a cell between those of the box's
widened corners; a point of the segment lies in a row visited, and within ``PAD`` (far
above the ~1e-14 m rounding of the row arithmetic) of the x-range computed for that row.
Points outside the grid are clamped to its border cells (every box lies inside the grid).

The cell side is a choice: about one box per cell (``sqrt(area / count)``), but no
smaller than the mean box side (so a box spans a few cells, not many).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from mrpp_env._jit import njit

PAD: float = 1e-6
"""Metres by which boxes and segment row ranges are widened (rounding safety)."""


class BoxGrid(NamedTuple):
    """The index (see the module docstring).

    Attributes:
        meta: (5,) float64 ``[origin_x, origin_y, cell, nx, ny]`` (metres; counts).
        start: (nx·ny + 1,) int64 cell offsets into ``items``.
        items: (L,) int64 box indices.
    """

    meta: np.ndarray
    start: np.ndarray
    items: np.ndarray


@njit
def cell_index(v, origin, inv_cell, n):  # pragma: no cover
    """Cell of coordinate ``v`` along one axis, clamped to ``[0, n - 1]``."""
    k = math.floor((v - origin) * inv_cell)
    if k < 0:
        return 0
    if k > n - 1:
        return n - 1
    return int(k)


@njit
def _fill(boxes, ox, oy, inv, nx, ny, start, items):  # pragma: no cover
    """Count (``items`` empty) or fill the cells of every box; ``start`` (nx·ny + 1,)."""
    count = items.shape[0] == 0
    if count:
        start[:] = 0
    for b in range(boxes.shape[0]):
        i0 = cell_index(boxes[b, 0] - PAD, ox, inv, nx)
        i1 = cell_index(boxes[b, 2] + PAD, ox, inv, nx)
        j0 = cell_index(boxes[b, 1] - PAD, oy, inv, ny)
        j1 = cell_index(boxes[b, 3] + PAD, oy, inv, ny)
        for j in range(j0, j1 + 1):
            for i in range(i0, i1 + 1):
                c = j * nx + i
                if count:
                    start[c + 1] += 1
                else:
                    items[start[c]] = b
                    start[c] += 1


def box_grid(boxes: np.ndarray, cell: float | None = None) -> BoxGrid:
    """Index (K, 4) boxes ``[xmin, ymin, xmax, ymax]`` (metres) on a uniform grid.

    Args:
        boxes: (K, 4) float64; K may be 0.
        cell: the cell side in metres; ``None``: the module docstring's choice.

    Returns:
        The :class:`BoxGrid`, covering every box.
    """
    boxes = np.ascontiguousarray(boxes, dtype=np.float64).reshape(-1, 4)
    if len(boxes) == 0:
        meta = np.array([0.0, 0.0, 1.0, 1.0, 1.0])
        return BoxGrid(meta, np.zeros(2, dtype=np.int64), np.zeros(0, dtype=np.int64))
    lo = boxes[:, :2].min(axis=0) - 2 * PAD
    hi = boxes[:, 2:].max(axis=0) + 2 * PAD
    extent = np.maximum(hi - lo, 1e-3)
    if cell is None:
        mean_side = float(np.mean(boxes[:, 2:] - boxes[:, :2]))
        cell = max(math.sqrt(float(extent[0] * extent[1]) / len(boxes)), mean_side, 1e-3)
    nx, ny = (int(min(math.ceil(e / cell), 4096)) for e in extent)
    inv = 1.0 / cell
    start = np.zeros(nx * ny + 1, dtype=np.int64)
    _fill(boxes, lo[0], lo[1], inv, nx, ny, start, np.zeros(0, dtype=np.int64))
    np.cumsum(start, out=start)
    items = np.empty(int(start[-1]), dtype=np.int64)
    fill_start = start[:-1].copy()
    _fill(boxes, lo[0], lo[1], inv, nx, ny, fill_start, items)
    meta = np.array([lo[0], lo[1], cell, float(nx), float(ny)])
    return BoxGrid(meta, start, items)


@njit
def segment_rows(ay, by, meta):  # pragma: no cover
    """``(first, last, step)`` of the rows a segment from ``a`` to ``b`` may touch, from
    ``a``'s row to ``b``'s (iterate ``range(first, last + step, step)``)."""
    inv = 1.0 / meta[2]
    ny = int(meta[4])
    ja = cell_index(ay - PAD if ay <= by else ay + PAD, meta[1], inv, ny)
    jb = cell_index(by + PAD if ay <= by else by - PAD, meta[1], inv, ny)
    return ja, jb, (1 if jb >= ja else -1)


@njit
def row_cells(ax, ay, bx, by, j, meta):  # pragma: no cover
    """``(first, last, step)`` of the columns of row ``j`` the segment a-b may touch,
    ordered from ``a``'s side (``first > last`` with ``step = 1``: none)."""
    ox = meta[0]
    oy = meta[1]
    cell = meta[2]
    inv = 1.0 / cell
    nx = int(meta[3])
    ymin = min(ay, by)
    ymax = max(ay, by)
    xmin = min(ax, bx)
    xmax = max(ax, bx)
    ya = max(ymin, oy + j * cell - PAD)
    yb = min(ymax, oy + (j + 1) * cell + PAD)
    if ya > yb:
        return 1, 0, 1
    dy = by - ay
    if dy == 0.0:
        xa = xmin
        xb = xmax
    else:
        x1 = ax + (ya - ay) / dy * (bx - ax)
        x2 = ax + (yb - ay) / dy * (bx - ax)
        xa = max(min(x1, x2), xmin)
        xb = min(max(x1, x2), xmax)
    i0 = cell_index(xa - PAD, ox, inv, nx)
    i1 = cell_index(xb + PAD, ox, inv, nx)
    if ax <= bx:
        return i0, i1, 1
    return i1, i0, -1
