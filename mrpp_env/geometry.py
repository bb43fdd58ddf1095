"""Plain-numpy geometry of the world: obstacle rectangles, their edges and inflations.

An obstacle is a row ``[cx, cy, length, width, angle]`` (metres, radians): a rectangle
of ``length`` along its local x axis and ``width`` along local y, rotated by ``angle``
counter-clockwise about its centre ``(cx, cy)``. The arena is ``[0, W]²`` with walls on
its border.
"""

from __future__ import annotations

import math

import numpy as np

OBSTACLE_FIELDS: tuple[str, ...] = ("cx", "cy", "length", "width", "angle")

# Action n in 0..7 moves along n·pi/4 counter-clockwise from +x; 8 is stop (zero move).
ACTION_DIRECTIONS: np.ndarray = np.concatenate(
    [
        np.stack([np.cos(np.arange(8) * math.pi / 4), np.sin(np.arange(8) * math.pi / 4)], axis=1),
        np.zeros((1, 2)),
    ]
)
"""(9, 2) float64: unit direction of each action (row 8, stop, is zero)."""


def rectangle_corners(obstacles: np.ndarray) -> np.ndarray:
    """Corners of each obstacle rectangle, counter-clockwise.

    Args:
        obstacles: (M, 5) ``[cx, cy, length, width, angle]``.

    Returns:
        (M, 4, 2) float64 corners, counter-clockwise starting at local (-L/2, -W/2).
    """
    obstacles = np.asarray(obstacles, dtype=np.float64).reshape(-1, 5)
    half_l = obstacles[:, 2:3] / 2
    half_w = obstacles[:, 3:4] / 2
    local_x = np.concatenate([-half_l, half_l, half_l, -half_l], axis=1)  # (M, 4)
    local_y = np.concatenate([-half_w, -half_w, half_w, half_w], axis=1)
    c = np.cos(obstacles[:, 4:5])
    s = np.sin(obstacles[:, 4:5])
    x = obstacles[:, 0:1] + c * local_x - s * local_y
    y = obstacles[:, 1:2] + s * local_x + c * local_y
    return np.stack([x, y], axis=-1)


def wall_segments(arena_size: float) -> np.ndarray:
    """The 4 arena walls as segments, (4, 4) ``[x0, y0, x1, y1]``."""
    w = float(arena_size)
    return np.array(
        [[0.0, 0.0, w, 0.0], [w, 0.0, w, w], [w, w, 0.0, w], [0.0, w, 0.0, 0.0]], dtype=np.float64
    )


def obstacle_segments(obstacles: np.ndarray) -> np.ndarray:
    """Edges of every obstacle rectangle, (4M, 4) ``[x0, y0, x1, y1]`` (obstacle-major)."""
    corners = rectangle_corners(obstacles)
    nxt = np.roll(corners, -1, axis=1)
    return np.concatenate([corners, nxt], axis=-1).reshape(-1, 4)


def inflated_polygons(obstacles: np.ndarray, inflation: float) -> np.ndarray:
    """Convex octagons that circumscribe each rectangle inflated by ``inflation``.

    The Minkowski sum of a rectangle and a disc of radius ``inflation`` is a rounded
    rectangle; each quarter-circle corner is replaced by its two tangents at ±22.5°
    from the diagonal, so the octagon contains the rounded rectangle, coincides with it
    along the four sides and exceeds it by at most ``inflation·(1/cos 22.5° − 1)``
    (≈ 8 % of the inflation) at the corners.

    Args:
        obstacles: (M, 5) obstacle rows.
        inflation: offset distance in metres (> 0).

    Returns:
        (M, 8, 2) float64 vertices, counter-clockwise.
    """
    obstacles = np.asarray(obstacles, dtype=np.float64).reshape(-1, 5)
    corners = rectangle_corners(obstacles)  # (M, 4, 2) ccw
    angle = obstacles[:, 4]
    ex = np.stack([np.cos(angle), np.sin(angle)], axis=-1)  # local +x in world
    ey = np.stack([-np.sin(angle), np.cos(angle)], axis=-1)  # local +y in world
    t = inflation * math.tan(math.pi / 8)
    # Outward normals of the side arriving at each ccw corner and of the side leaving it;
    # the corner's two octagon vertices lie on the arriving then the leaving offset side.
    n_in = np.stack([-ex, -ey, ex, ey], axis=1)  # (M, 4, 2)
    n_out = np.stack([-ey, ex, ey, -ex], axis=1)
    first = corners + inflation * n_in + t * n_out
    second = corners + inflation * n_out + t * n_in
    return np.stack([first, second], axis=2).reshape(-1, 8, 2)


def point_rectangle_distance(points: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
    """Signed distance from points to each rectangle (negative inside).

    Args:
        points: (K, 2) positions.
        obstacles: (M, 5) obstacle rows.

    Returns:
        (K, M) float64 signed distances in metres.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    obstacles = np.asarray(obstacles, dtype=np.float64).reshape(-1, 5)
    d = points[:, None, :] - obstacles[None, :, :2]
    c = np.cos(obstacles[:, 4])
    s = np.sin(obstacles[:, 4])
    lx = np.abs(c * d[..., 0] + s * d[..., 1]) - obstacles[:, 2] / 2
    ly = np.abs(-s * d[..., 0] + c * d[..., 1]) - obstacles[:, 3] / 2
    outside = np.hypot(np.maximum(lx, 0.0), np.maximum(ly, 0.0))
    inside = np.minimum(np.maximum(lx, ly), 0.0)
    return outside + inside


def clearance_to_static(points: np.ndarray, obstacles: np.ndarray, arena_size: float) -> np.ndarray:
    """Distance from each point to the nearest obstacle or wall (negative if inside).

    Args:
        points: (K, 2) positions.
        obstacles: (M, 5) obstacle rows (M may be 0).
        arena_size: W in metres.

    Returns:
        (K,) float64 clearance in metres.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    walls = np.minimum(points, arena_size - points).min(axis=1)
    if len(obstacles) == 0:
        return walls
    return np.minimum(walls, point_rectangle_distance(points, obstacles).min(axis=1))
