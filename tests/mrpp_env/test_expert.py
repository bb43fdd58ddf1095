"""Tests of mrpp_env.planner's expert: the swept-disc move check and the labelling rule,
hand cases and greedy rollouts in random worlds (the distance fields: test_planner.py)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import assume, given, settings
from planner_support import (
    CONFIG,
    INFLATION,
    RADIUS,
    W,
    free_points,
    point_segment_distance,
    random_obstacles,
    world_strategy,
)

from mrpp_env.config import STOP_ACTION
from mrpp_env.geometry import ACTION_DIRECTIONS, obstacle_segments, point_rectangle_distance
from mrpp_env.planner import DistanceField, VisibilityGraphPlanner, expert_actions, move_collides

# ------------------------------------------------------------------------------ helpers


def segment_rectangles_distance(a: np.ndarray, b: np.ndarray, obstacles: np.ndarray) -> float:
    """Exact distance from segment a-b to the nearest rectangle (0 if they meet).

    Independent of the planner: segment-segment distances to every rectangle edge, and
    zero if an end point lies inside a rectangle.
    """
    if len(obstacles) == 0:
        return math.inf
    if point_rectangle_distance(np.stack([a, b]), obstacles).min() <= 0.0:
        return 0.0
    edges = obstacle_segments(obstacles)
    c, d = edges[:, :2], edges[:, 2:]

    def cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    r = b - a
    s = d - c
    den = cross(r, s)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = cross(c - a, s) / den
        u = cross(c - a, r) / den
    crosses = (den != 0) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    if crosses.any():
        return 0.0
    dist = np.minimum.reduce(
        [
            point_segment_distance(a[None], c, d),
            point_segment_distance(b[None], c, d),
            point_segment_distance(c, a[None], b[None]),
            point_segment_distance(d, a[None], b[None]),
        ]
    )
    return float(dist.min())


def greedy_rollout(
    planner: DistanceField, obstacles: np.ndarray, start: np.ndarray, steps: int = 150
) -> tuple[bool, list[tuple[np.ndarray, np.ndarray]]]:
    """Follow the expert from ``start`` to goal 0; returns (reached, moves made)."""
    pos = start.astype(np.float64).copy()
    moves = []
    for _ in range(steps):
        actions, _ = expert_actions(planner, pos[None], np.array([0]), obstacles, CONFIG)
        a = int(actions[0])
        if a == STOP_ACTION:
            break
        new = pos + CONFIG.l_step * ACTION_DIRECTIONS[a]
        moves.append((pos, new))
        pos = new
    reached = np.linalg.norm(pos - planner.goals[0]) <= CONFIG.goal_tolerance
    return bool(reached), moves


# ---------------------------------------------------------------------- greedy rollouts


@settings(max_examples=10, deadline=None, derandomize=True)
@given(world=world_strategy())
def test_expert_greedy_path_never_collides(world: tuple[int, str, int]) -> None:
    seed, map_type, count = world
    rng = np.random.default_rng(seed)
    obstacles = random_obstacles(rng, count, map_type)
    start, goal = free_points(rng, obstacles, 2)
    planner = VisibilityGraphPlanner.build(obstacles, goal[None], W, INFLATION)
    assume(np.isfinite(planner.distance(start[None], np.array([0]))[0]))
    _, moves = greedy_rollout(planner, obstacles, start)
    for a, b in moves:
        assert segment_rectangles_distance(a, b, obstacles) >= RADIUS - 1e-9
        assert np.all((b >= RADIUS - 1e-9) & (b <= W - RADIUS + 1e-9))


def test_expert_greedy_path_reaches_goal_in_most_worlds() -> None:
    reached = []
    for seed in range(40):
        rng = np.random.default_rng(1000 + seed)
        obstacles = random_obstacles(
            rng, int(rng.integers(20, 41)), ("simple", "complex")[seed % 2]
        )
        start, goal = free_points(rng, obstacles, 2)
        planner = VisibilityGraphPlanner.build(obstacles, goal[None], W, INFLATION)
        if not np.isfinite(planner.distance(start[None], np.array([0]))[0]):
            continue
        ok, moves = greedy_rollout(planner, obstacles, start)
        reached.append(ok)
        for a, b in moves:
            assert segment_rectangles_distance(a, b, obstacles) >= RADIUS - 1e-9
    assert len(reached) >= 30
    assert np.mean(reached) >= 0.95


# --------------------------------------------------------------------------- hand cases


def test_move_collides_hand_case() -> None:
    obstacles = np.array([[10.0, 10.0, 2.0, 0.5, 0.0]])  # y in [9.75, 10.25]
    positions = np.array([[10.0, 9.5], [0.3, 5.0], [10.0, 9.52], [5.0, 5.0]])
    hit = move_collides(positions, obstacles, W, RADIUS, 0.5)
    assert hit.shape == (4, 9) and hit.dtype == bool
    # Below the bar, 0.25 from it: up and the up-diagonals hit, along and away do not.
    assert hit[0].tolist() == [False, True, True, True, False, False, False, False, False]
    # Near the left wall: the moves to x = -0.2 / 0.3 - 0.354 leave [r, W - r].
    assert hit[1].tolist() == [False, False, False, True, True, True, False, False, False]
    # A sliding move that passes 0.19 < r from the bar's corner collides.
    corner = np.array([[11.2, 9.56]])
    assert move_collides(corner, obstacles, W, RADIUS, 0.5)[0, 4]
    assert not move_collides(corner + [0.0, -0.02], obstacles, W, RADIUS, 0.5)[0, 4]
    assert not hit[3].any()
    assert not hit[:, STOP_ACTION].any()


def test_move_collides_lets_a_penetrating_robot_back_off() -> None:
    obstacles = np.array([[10.0, 10.0, 2.0, 0.5, 0.0]])
    pos = np.array([[10.0, 9.56]])  # 0.19 from the bar: 1 cm penetration
    hit = move_collides(pos, obstacles, W, RADIUS, 0.5)[0]
    assert hit[2] and hit[1] and hit[3]  # closer
    assert not hit[6] and not hit[0] and not hit[4]  # away / along


def test_expert_stops_within_tolerance_and_moves_otherwise() -> None:
    obstacles = np.array([[10.0, 10.0, 3.0, 0.5, 0.0]])
    goals = np.array([[10.0, 12.0], [2.0, 2.0]])
    planner = VisibilityGraphPlanner.build(obstacles, goals, W, INFLATION)
    positions = np.array([[10.3, 12.3], [2.0, 2.0 + CONFIG.goal_tolerance], [6.0, 2.0]])
    actions, dist = expert_actions(planner, positions, np.array([0, 1, 1]), obstacles, CONFIG)
    assert actions.dtype == np.int64 and dist.dtype == np.float64
    assert actions.tolist()[:2] == [STOP_ACTION, STOP_ACTION]
    assert actions[2] == 4  # straight to -x
    np.testing.assert_allclose(dist, planner.distance(positions, np.array([0, 1, 1])))
    # Below the wall: the expert goes around, never through it.
    a, _ = expert_actions(planner, np.array([[10.0, 9.4]]), np.array([0]), obstacles, CONFIG)
    assert a[0] not in (1, 2, 3, STOP_ACTION)


def test_expert_ties_go_to_lowest_index() -> None:
    goals = np.array([[10.0, 15.0]])
    planner = VisibilityGraphPlanner.build(np.zeros((0, 5)), goals, W, INFLATION)
    # Goal straight up: 1 (45°) and 3 (135°) are equally good but 2 (90°) is best.
    a, _ = expert_actions(
        planner, np.array([[10.0, 10.0]]), np.array([0]), np.zeros((0, 5)), CONFIG
    )
    assert a[0] == 2
    # Goal at 22.5°: directions 0 and 1 end equally far away; lowest index wins.
    p = np.array([[10.0, 10.0]])
    g = p[0] + 3.0 * np.array([math.cos(math.pi / 8), math.sin(math.pi / 8)])
    planner = VisibilityGraphPlanner.build(np.zeros((0, 5)), g[None], W, INFLATION)
    d = planner.distance(p + 0.5 * ACTION_DIRECTIONS[:2], np.zeros(2, dtype=np.int64))
    a, _ = expert_actions(planner, p, np.array([0]), np.zeros((0, 5)), CONFIG)
    assert a[0] == (0 if d[0] <= d[1] else 1)
