"""Is a team's straight-line move contact-free? (numba; :mod:`mrpp_env.physics`'s fast path)

Each robot is a disc of radius ``r`` moving at constant velocity from its start to
``start + move`` over the step (a parked robot does not move). The move is *clear* when,
at every instant of the step, every disc keeps more than ``margin`` metres from every
obstacle rectangle, from the arena's border and from every other disc:

* disc-obstacle: the distance between the segment ``start -> start + move`` and the
  rectangle (0 when they cross or the start is inside) exceeds ``r + margin``;
* disc-border: the segment's bounding box stays ``r + margin`` inside ``[0, W]²``;
* disc-disc: the least distance of the relative motion ``Δp + t Δd``, ``t ∈ [0, 1]``,
  exceeds ``2 r + margin`` (robots move simultaneously, so this is the pair's closest
  approach, not the distance between their two segments).

Bounding boxes reject most pairs first; the cost is O(N·M + N²) box tests (about
0.1 ms for 240 robots and 480 obstacles), small beside the step it can save.
"""

from __future__ import annotations

import math

from mrpp_env._jit import njit


@njit
def _point_segment_sq(px, py, ax, ay, bx, by):  # pragma: no cover
    """Squared distance from point p to segment a-b."""
    dx = bx - ax
    dy = by - ay
    den = dx * dx + dy * dy
    t = 0.0
    if den > 0.0:
        t = min(max(((px - ax) * dx + (py - ay) * dy) / den, 0.0), 1.0)
    ex = ax + t * dx - px
    ey = ay + t * dy - py
    return ex * ex + ey * ey


@njit
def _segments_cross(ax, ay, bx, by, cx, cy, dx, dy):  # pragma: no cover
    """True if segments a-b and c-d intersect (touching counts)."""
    d1 = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    d2 = (bx - ax) * (dy - ay) - (by - ay) * (dx - ax)
    d3 = (dx - cx) * (ay - cy) - (dy - cy) * (ax - cx)
    d4 = (dx - cx) * (by - cy) - (dy - cy) * (bx - cx)
    return d1 * d2 <= 0.0 and d3 * d4 <= 0.0


@njit
def _segment_rectangle_sq(ax, ay, bx, by, corners, m):  # pragma: no cover
    """Squared distance from segment a-b to the convex quadrilateral ``corners[m]``
    (counter-clockwise); 0 when they cross or ``a`` is inside."""
    inside = True
    best = math.inf
    for e in range(4):
        cx = corners[m, e, 0]
        cy = corners[m, e, 1]
        dx = corners[m, (e + 1) % 4, 0]
        dy = corners[m, (e + 1) % 4, 1]
        if (dx - cx) * (ay - cy) - (dy - cy) * (ax - cx) < 0.0:
            inside = False
        if _segments_cross(ax, ay, bx, by, cx, cy, dx, dy):
            return 0.0
        best = min(
            best,
            _point_segment_sq(ax, ay, cx, cy, dx, dy),
            _point_segment_sq(bx, by, cx, cy, dx, dy),
            _point_segment_sq(cx, cy, ax, ay, bx, by),
        )
    return 0.0 if inside else best


@njit
def team_move_clear(starts, moves, radius, margin, corners, boxes, arena):  # pragma: no cover
    """True if the team's move is contact-free (module docstring).

    Args:
        starts: (N, 2) float64 disc centres at the start of the step, metres.
        moves: (N, 2) float64 displacements over the step (0 for parked robots).
        radius: disc radius ``r``; margin: clearance required beyond contact, metres.
        corners: (M, 4, 2) obstacle corners, counter-clockwise.
        boxes: (M, 4) their bounding boxes ``[xmin, ymin, xmax, ymax]``.
        arena: W, the arena side in metres.
    """
    n = starts.shape[0]
    reach = radius + margin
    pair = 2.0 * radius + margin
    for i in range(n):
        ax = starts[i, 0]
        ay = starts[i, 1]
        bx = ax + moves[i, 0]
        by = ay + moves[i, 1]
        xmin = min(ax, bx)
        xmax = max(ax, bx)
        ymin = min(ay, by)
        ymax = max(ay, by)
        if xmin <= reach or ymin <= reach or xmax >= arena - reach or ymax >= arena - reach:
            return False
        for m in range(boxes.shape[0]):
            if (
                xmax + reach <= boxes[m, 0]
                or xmin - reach >= boxes[m, 2]
                or ymax + reach <= boxes[m, 1]
                or ymin - reach >= boxes[m, 3]
            ):
                continue
            if _segment_rectangle_sq(ax, ay, bx, by, corners, m) <= reach * reach:
                return False
        for j in range(i + 1, n):
            cx = starts[j, 0]
            cy = starts[j, 1]
            ex = cx + moves[j, 0]
            ey = cy + moves[j, 1]
            if (
                xmax + pair <= min(cx, ex)
                or xmin - pair >= max(cx, ex)
                or ymax + pair <= min(cy, ey)
                or ymin - pair >= max(cy, ey)
            ):
                continue
            px = cx - ax
            py = cy - ay
            qx = moves[j, 0] - moves[i, 0]
            qy = moves[j, 1] - moves[i, 1]
            den = qx * qx + qy * qy
            t = 0.0
            if den > 0.0:
                t = min(max(-(px * qx + py * qy) / den, 0.0), 1.0)
            rx = px + t * qx
            ry = py + t * qy
            if rx * rx + ry * ry <= pair * pair:
                return False
    return True


@njit
def glide(before, velocity_dt, substeps, after):  # pragma: no cover
    """``after = before + velocity_dt`` added ``substeps`` times, element by element in
    the order pymunk's integrator adds (so the result is its bit for bit); (N, 2)."""
    for i in range(before.shape[0]):
        for k in range(2):
            p = before[i, k]
            step = velocity_dt[i, k]
            for _ in range(substeps):
                p = p + step
            after[i, k] = p
