"""The segment-intersection parameters, one compiled function for the lidar, the line of
sight and the planner's free-space boundary."""

from __future__ import annotations

from mrpp_env._jit import njit

PARALLEL_EPS: float = 1e-15
"""``|r × s|`` below this counts as parallel (no intersection)."""


@njit
def intersection_params(px, py, rx, ry, qx, qy, sx, sy):  # pragma: no cover
    """Parameters ``(t, u)`` of the intersection ``p + t·r = q + u·s`` of two lines.

    Callers test the ranges they need (a ray: ``t >= 0``; a segment: ``0 <= t <= 1``;
    the other segment: ``0 <= u <= 1``). Parallel lines (``|r × s| < 1e-15``) give
    ``(-1, -1)``, outside every range.
    """
    den = rx * sy - ry * sx
    if abs(den) < PARALLEL_EPS:
        return -1.0, -1.0
    wx = qx - px
    wy = qy - py
    return (wx * sy - wy * sx) / den, (wx * ry - wy * rx) / den
