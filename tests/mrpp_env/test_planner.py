"""Tests of mrpp_env.planner's distance fields: exact geodesics of the visibility
planner, the reference grid, the grid planner and the field dispatch (the expert's
moves: test_expert.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from planner_support import (
    CONFIG,
    INFLATION,
    RADIUS,
    SETTINGS,
    W,
    clear_of,
    free_points,
    point_segment_distance,
    random_obstacles,
    world_strategy,
)
from scipy.spatial import ConvexHull

from mrpp_env.config import STOP_ACTION
from mrpp_env.geometry import ACTION_DIRECTIONS, inflated_polygons, point_rectangle_distance
from mrpp_env.planner import (
    DistanceField,
    GridPlanner,
    VisibilityGraphPlanner,
    build_distance_field,
    expert_actions,
    fine_grid_reference_distance,
)

# -------------------------------------------------------------------------- exact cases


@pytest.mark.parametrize("angle", [0.0, 0.3, math.pi / 2])
@pytest.mark.parametrize("start_x", [9.2, 10.0, 11.7])
def test_single_wall_is_shorter_hull_chain(angle: float, start_x: float) -> None:
    obstacles = np.array([[10.0, 10.0, 3.0, 0.5, angle]])
    if angle == math.pi / 2:  # wall along y: go from left to right
        start, goal = np.array([8.0, start_x]), np.array([12.5, 10.4])
    else:
        start, goal = np.array([start_x, 8.0]), np.array([10.4, 12.5])
    planner = VisibilityGraphPlanner.build(obstacles, goal[None], W, INFLATION)
    octagon = inflated_polygons(obstacles, INFLATION)[0]
    pts = np.vstack([octagon, start, goal])
    hull = list(ConvexHull(pts).vertices)
    i, j = hull.index(8), hull.index(9)
    ring = pts[hull + hull[:1]]
    lengths = np.linalg.norm(np.diff(ring, axis=0), axis=1)
    lo, hi = min(i, j), max(i, j)
    chain = lengths[lo:hi].sum()
    expected = min(chain, lengths.sum() - chain)
    got = planner.distance(start[None], np.array([0]))[0]
    assert got == pytest.approx(expected, abs=1e-9)
    assert got > np.linalg.norm(goal - start) + 1e-3


def test_straight_line_when_nothing_blocks() -> None:
    obstacles = np.array([[10.0, 10.0, 3.0, 0.5, 0.0], [4.0, 15.0, 1.0, 0.5, 1.0]])
    goals = np.array([[2.0, 2.0], [18.0, 3.0]])
    planner = VisibilityGraphPlanner.build(obstacles, goals, W, INFLATION)
    points = np.array([[5.0, 5.0], [17.0, 8.0], [2.0, 9.0]])
    ids = np.array([0, 1, 0])
    expected = np.linalg.norm(points - goals[ids], axis=1)
    np.testing.assert_allclose(planner.distance(points, ids), expected, rtol=0, atol=1e-12)
    # Also with no obstacles at all.
    empty = VisibilityGraphPlanner.build(np.zeros((0, 5)), goals, W, INFLATION)
    np.testing.assert_allclose(empty.distance(points, ids), expected, rtol=0, atol=1e-12)


def boxed_world() -> np.ndarray:
    """Four 3 m walls enclosing the square around (10, 10), overlapping at the corners."""
    return np.array(
        [
            [10.0, 11.25, 3.0, 0.5, 0.0],
            [10.0, 8.75, 3.0, 0.5, 0.0],
            [8.75, 10.0, 3.0, 0.5, math.pi / 2],
            [11.25, 10.0, 3.0, 0.5, math.pi / 2],
        ]
    )


def test_boxed_in_robot_cannot_reach_goal() -> None:
    obstacles = boxed_world()
    goals = np.array([[3.0, 3.0], [10.3, 9.8]])
    planner = VisibilityGraphPlanner.build(obstacles, goals, W, INFLATION)
    d = planner.distance(np.array([[10.0, 10.0], [10.0, 10.0], [3.0, 4.0]]), np.array([0, 1, 1]))
    assert d[0] == math.inf
    assert d[1] == pytest.approx(math.hypot(0.3, 0.2), abs=1e-12)
    assert d[2] == math.inf
    actions, dist = expert_actions(
        planner, np.array([[10.0, 10.0]]), np.array([0]), obstacles, CONFIG
    )
    assert actions[0] == STOP_ACTION and dist[0] == math.inf
    grid = GridPlanner.build(obstacles, goals, W, INFLATION, resolution=0.1)
    assert grid.distance(np.array([[10.0, 10.0]]), np.array([0]))[0] == math.inf


def test_point_in_inflation_zone_is_finite_and_at_least_straight_line() -> None:
    obstacles = np.array([[10.0, 10.0, 2.0, 0.5, 0.4], [5.0, 5.0, 3.0, 0.5, 2.0]])
    goals = np.array([[10.0, 13.0], [1.0, 1.0]])
    planner = VisibilityGraphPlanner.build(obstacles, goals, W, INFLATION)
    rng = np.random.default_rng(0)
    # Points 0 .. inflation from the first rectangle's boundary, and near a wall.
    pts = rng.uniform(8.0, 12.0, size=(4000, 2))
    sd = point_rectangle_distance(pts, obstacles[:1])[:, 0]
    pts = pts[(sd > 0.0) & (sd < INFLATION)][:200]
    pts = np.vstack([pts, [[0.05, 7.0], [19.9, 19.9]]])
    for gid in (0, 1):
        ids = np.full(len(pts), gid)
        d = planner.distance(pts, ids)
        assert np.all(np.isfinite(d))
        assert np.all(d >= np.linalg.norm(pts - goals[gid], axis=1) - 1e-9)
    # Deeper in the zone is farther, along a ray straight out of the long side.
    normal = np.array([-math.sin(0.4), math.cos(0.4)])
    base = np.array([10.0, 10.0]) - normal * 0.25  # on the side facing away from goal 0
    ray = base[None] - normal[None] * np.array([0.02, 0.08, 0.15, 0.21])[:, None]
    d = planner.distance(ray, np.zeros(4, dtype=np.int64))
    assert np.all(np.diff(d) < 0)


def test_goal_in_inflation_zone_is_projected() -> None:
    obstacles = np.array([[10.0, 10.0, 2.0, 0.5, 0.0]])
    goal = np.array([[10.0, 10.35]])  # 0.1 m from the top side: inside the inflation
    planner = VisibilityGraphPlanner.build(obstacles, goal, W, INFLATION)
    assert planner.goal_offset[0] == pytest.approx(INFLATION - 0.1, abs=1e-12)
    d = planner.distance(np.array([[10.0, 8.0]]), np.array([0]))[0]
    assert np.isfinite(d) and d > 2.35


def test_distance_does_not_depend_on_batching() -> None:
    rng = np.random.default_rng(5)
    obstacles = random_obstacles(rng, 35, "complex")
    goals = free_points(rng, obstacles, 15)
    planner = VisibilityGraphPlanner.build(obstacles, goals, W, INFLATION)
    pts = free_points(rng, obstacles, 15)
    cand = (pts[:, None, :] + 0.5 * ACTION_DIRECTIONS[None]).reshape(-1, 2)
    ids = np.repeat(np.arange(15), 9)
    batched = planner.distance(cand, ids)
    perm = rng.permutation(len(cand))
    np.testing.assert_array_equal(planner.distance(cand[perm], ids[perm]), batched[perm])
    single = np.array([planner.distance(c[None], i[None])[0] for c, i in zip(cand, ids)])
    np.testing.assert_array_equal(single, batched)


# ------------------------------------------------------------------------ random worlds


@SETTINGS
@given(world=world_strategy())
def test_visibility_matches_fine_grid_reference(world: tuple[int, str, int]) -> None:
    """vis <= ref (every reference path is valid) and ref <= 1.01 vis.

    Random worlds contain corridors between obstacles that are free but narrower than
    the reference grid's spacing (e.g. 0.2 mm wide: two rectangles 0.4402 m apart); the
    exact planner uses them, the grid cannot. The upper check therefore uses the
    reference on the map inflated 5 cm less, which opens such corridors: its geodesic
    is at most the true one, so ``ref(inflation - 0.05) <= 1.01 vis`` still holds.
    """
    seed, map_type, count = world
    rng = np.random.default_rng(seed)
    obstacles = random_obstacles(rng, count, map_type)
    start, goal = free_points(rng, obstacles, 2, step=0.05)
    planner = VisibilityGraphPlanner.build(obstacles, goal[None], W, INFLATION)
    d_vis = planner.distance(start[None], np.array([0]))[0]
    d_ref = fine_grid_reference_distance(
        obstacles, W, INFLATION, start, goal, resolution=0.05, neighbourhood=5
    )
    d_wide = fine_grid_reference_distance(
        obstacles, W, INFLATION - 0.05, start, goal, resolution=0.05, neighbourhood=5
    )
    if np.isfinite(d_ref):
        assert np.isfinite(d_vis)
    if np.isfinite(d_vis):
        assert np.isfinite(d_wide)
    assume(np.isfinite(d_vis))
    assert d_vis >= np.linalg.norm(goal - start) - 1e-9
    assert d_vis <= d_ref + 1e-9
    assert d_wide <= 1.01 * d_vis + 1e-9
    assert d_wide <= d_ref + 1e-9


def _separation(p: np.ndarray, q: np.ndarray) -> float:
    """Distance between two convex polygons (V, 2), 0 when they overlap (SAT)."""
    for poly in (p, q):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)
        pp, qq = p @ normals.T, q @ normals.T
        if np.any((pp.max(0) < qq.min(0)) | (qq.max(0) < pp.min(0))):
            break
    else:
        return 0.0
    d = [
        point_segment_distance(v[None], a, np.roll(a, -1, 0)).min()
        for a, b in ((p, q), (q, p))
        for v in b
    ]
    return float(min(d))


def without_narrow_corridors(obstacles: np.ndarray, gap: float) -> np.ndarray:
    """Drop obstacles whose inflated octagon leaves a corridor narrower than ``gap``
    (but open) to another octagon or to the free box; the reference grid cannot pass
    such corridors, the exact planner can."""
    polys = inflated_polygons(obstacles, INFLATION)
    keep = np.ones(len(obstacles), dtype=bool)
    for i, p in enumerate(polys):
        box = np.concatenate([p - INFLATION, (W - INFLATION) - p]).min()
        if 0.0 < box < gap:
            keep[i] = False
            continue
        for j in range(i):
            if keep[j] and 0.0 < _separation(p, polys[j]) < gap:
                keep[i] = False
                break
    return obstacles[keep]


@SETTINGS
@given(world=world_strategy())
def test_visibility_within_one_percent_of_fine_grid_reference(world) -> None:
    """Same inflation for both, worlds without corridors narrower than 3 grid cells:
    ``vis <= ref <= 1.01 vis`` and the same reachability."""
    seed, map_type, count = world
    rng = np.random.default_rng(seed)
    obstacles = without_narrow_corridors(random_obstacles(rng, count, map_type), 0.15)
    start, goal = free_points(rng, obstacles, 2, clearance=INFLATION + 0.01, step=0.05)
    planner = VisibilityGraphPlanner.build(obstacles, goal[None], W, INFLATION)
    d_vis = planner.distance(start[None], np.array([0]))[0]
    d_ref = fine_grid_reference_distance(obstacles, W, INFLATION, start, goal, 0.05, 5)
    assert np.isfinite(d_vis) == np.isfinite(d_ref)
    assume(np.isfinite(d_vis))
    assert d_vis <= d_ref + 1e-9
    assert d_ref <= 1.01 * d_vis + 1e-9


@SETTINGS
@given(world=world_strategy())
def test_distance_at_least_straight_line(world: tuple[int, str, int]) -> None:
    seed, map_type, count = world
    rng = np.random.default_rng(seed)
    obstacles = random_obstacles(rng, count, map_type)
    goals = free_points(rng, obstacles, 15)
    planner = VisibilityGraphPlanner.build(obstacles, goals, W, INFLATION)
    pts = rng.uniform(0.0, W, size=(300, 2))  # anywhere, also inside obstacles
    ids = rng.integers(0, 15, size=300)
    d = planner.distance(pts, ids)
    assert np.all(d >= np.linalg.norm(pts - goals[ids], axis=1) - 1e-9)
    free = clear_of(pts, obstacles, RADIUS)
    assert np.all((d[free] > 0) | (np.linalg.norm(pts - goals[ids], axis=1)[free] == 0))


def test_grid_planner_close_to_visibility_planner() -> None:
    ratios = []
    for seed in range(3):
        rng = np.random.default_rng(77 + seed)
        obstacles = random_obstacles(rng, 35, ("simple", "complex")[seed % 2])
        obstacles = without_narrow_corridors(obstacles, 0.15)  # the grid cannot pass them
        goals = free_points(rng, obstacles, 15, clearance=INFLATION + 0.01)
        vis = VisibilityGraphPlanner.build(obstacles, goals, W, INFLATION)
        grid = GridPlanner.build(obstacles, goals, W, INFLATION, resolution=0.05)
        assert grid.fields.shape == (15, 400, 400)
        pts = free_points(rng, obstacles, 60, clearance=INFLATION + 0.01)
        ids = rng.integers(0, 15, size=60)
        dv, dg = vis.distance(pts, ids), grid.distance(pts, ids)
        assert np.array_equal(np.isfinite(dv), np.isfinite(dg))
        keep = np.isfinite(dv) & (dv > 1.0)
        # 8-connected: up to 1/cos(22.5°) - 1 ≈ 8.2 % longer, plus a few cm at corners.
        assert np.all(dg[keep] >= 0.97 * dv[keep])
        assert np.all(dg[keep] <= 1.09 * dv[keep] + 0.05)
        ratios.append(dg[keep] / dv[keep])
    assert 1.0 < np.median(np.concatenate(ratios)) < 1.07


# ------------------------------------------------------------------ dispatch and inputs


def test_build_distance_field_dispatch_and_protocol() -> None:
    obstacles = np.array([[10.0, 10.0, 3.0, 0.5, 0.0]])
    goals = np.array([[10.0, 12.0]])
    vis = build_distance_field(CONFIG, obstacles, goals)
    grid = build_distance_field(
        CONFIG.replace(planner="grid", grid_resolution=0.1), obstacles, goals
    )
    assert isinstance(vis, VisibilityGraphPlanner) and isinstance(vis, DistanceField)
    assert isinstance(grid, GridPlanner) and isinstance(grid, DistanceField)
    assert vis.inflation == pytest.approx(CONFIG.robot_radius + CONFIG.planner_margin)
    q = np.array([[10.0, 8.0]])
    dv = vis.distance(q, np.array([0]))[0]
    dg = grid.distance(q, np.array([0]))[0]
    assert dv == pytest.approx(dg, rel=0.08)


def test_invalid_inputs_raise() -> None:
    planner = VisibilityGraphPlanner.build(np.zeros((0, 5)), np.array([[1.0, 1.0]]), W, INFLATION)
    with pytest.raises(ValueError, match="goal_ids"):
        planner.distance(np.array([[2.0, 2.0]]), np.array([1]))
    with pytest.raises(ValueError, match="inflation"):
        VisibilityGraphPlanner.build(np.zeros((0, 5)), np.zeros((1, 2)), W, 0.0)
    with pytest.raises(ValueError, match="grid"):
        fine_grid_reference_distance(np.zeros((0, 5)), W, INFLATION, [1.03, 1.0], [2.0, 2.0])
    d = fine_grid_reference_distance(np.zeros((0, 5)), W, INFLATION, [1.0, 1.0], [2.0, 3.0])
    assert d == pytest.approx(math.hypot(1.0, 2.0))
