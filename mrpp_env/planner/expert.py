"""The expert's labels: swept-disc move check and greedy descent (see
:mod:`mrpp_env.planner`)."""

from __future__ import annotations

import math

import numpy as np

from mrpp_env._jit import njit
from mrpp_env.config import STOP_ACTION, EnvConfig
from mrpp_env.geometry import ACTION_DIRECTIONS
from mrpp_env.planner.field import DistanceField

# --------------------------------------------------------------------------- the expert


@njit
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


@njit
def _move_collides_kernel(
    positions, obstacles, directions, arena_size, radius, l_step, out, work, near
):  # pragma: no cover
    """Fill ``out`` (N, A) bool, all False on entry; ``work`` (3, M) float64 and ``near``
    (M,) int64 are work space."""
    n = positions.shape[0]
    a_count = directions.shape[0]
    m_count = obstacles.shape[0]
    cos_a = work[0]
    sin_a = work[1]
    reach = work[2]
    for m in range(m_count):
        cos_a[m] = math.cos(obstacles[m, 4])
        sin_a[m] = math.sin(obstacles[m, 4])
        reach[m] = 0.5 * math.hypot(obstacles[m, 2], obstacles[m, 3]) + radius + l_step
    lo = radius
    hi = arena_size - radius
    tiny = 1e-12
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


def _move_collides(
    positions: np.ndarray,
    obstacles: np.ndarray,
    directions: np.ndarray,
    arena_size: float,
    radius: float,
    l_step: float,
) -> np.ndarray:
    """(N, A) bool: :func:`move_collides` for contiguous float64 inputs."""
    out = np.zeros((positions.shape[0], directions.shape[0]), dtype=np.bool_)
    m_count = obstacles.shape[0]
    _move_collides_kernel(
        positions,
        obstacles,
        directions,
        arena_size,
        radius,
        l_step,
        out,
        np.empty((3, m_count)),
        np.empty(m_count, dtype=np.int64),
    )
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
    actions, distance, _ = expert_decisions(field, positions, goal_ids, obstacles, config)
    return actions, distance


def expert_decisions(
    field: DistanceField,
    positions: np.ndarray,
    goal_ids: np.ndarray,
    obstacles: np.ndarray,
    config: EnvConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`expert_actions` plus the cost of every candidate action.

    The cost of an action is the geodesic length of the path it starts, in metres:
    ``l_step + d(p + l_step·dir_a, G)`` for a move, ``inf`` for a colliding move,
    ``l_step + d(p, G)`` for stop (a step spent without progress), and 0 for stop
    within ``goal_tolerance`` of the goal. The label is the argmin over the non-colliding
    moves (stop only as :func:`expert_actions` says), so ``costs[label]`` is the least
    cost whenever the label is a move. These costs give tie-aware accuracy (a predicted
    move whose cost is within 2 cm of the least) and regret in metres.

    Returns:
        actions (N,) int64, distance_to_goal (N,) float64 and costs (N, 9) float64.
    """
    positions = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 2)
    goal_ids = np.ascontiguousarray(goal_ids, dtype=np.int64).reshape(-1)
    obstacles = np.ascontiguousarray(obstacles, dtype=np.float64).reshape(-1, 5)
    n, a_count = len(positions), len(ACTION_DIRECTIONS)
    candidates = np.empty((n * a_count, 2))
    candidate_goals = np.empty(n * a_count, dtype=np.int64)
    _expert_candidates(
        positions, goal_ids, ACTION_DIRECTIONS, float(config.l_step), candidates, candidate_goals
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
    actions = np.empty(n, dtype=np.int64)
    distance = np.empty(n)
    _select_actions(
        cost,
        collides,
        positions,
        goals,
        goal_ids,
        float(config.goal_tolerance),
        STOP_ACTION,
        actions,
        distance,
    )
    costs = cost.reshape(n, a_count) + float(config.l_step)
    costs[collides] = np.inf
    at_goal = np.hypot(*(positions - goals[goal_ids]).T) <= config.goal_tolerance
    costs[at_goal, STOP_ACTION] = 0.0
    return actions, distance, costs


@njit
def _expert_candidates(positions, goal_ids, directions, l_step, points, ids):  # pragma: no cover
    """Fill ``points`` (9N, 2) with the candidates ``p + l_step·dir_a`` (robot-major) and
    ``ids`` (9N,) with their goals."""
    n = positions.shape[0]
    a_count = directions.shape[0]
    for k in range(n):
        for a in range(a_count):
            points[k * a_count + a, 0] = positions[k, 0] + l_step * directions[a, 0]
            points[k * a_count + a, 1] = positions[k, 1] + l_step * directions[a, 1]
            ids[k * a_count + a] = goal_ids[k]


@njit
def _select_actions(
    cost, collides, positions, goals, goal_ids, tolerance, stop, actions, distance
):  # pragma: no cover
    """Argmin over non-colliding candidates (ties: lowest index) and the stop rules, into
    ``actions`` (N,) int64 and ``distance`` (N,) float64."""
    n = positions.shape[0]
    a_count = collides.shape[1]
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
