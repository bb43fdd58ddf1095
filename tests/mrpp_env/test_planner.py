"""Tests of mrpp_env.planner: exact geodesics, the reference grid, the expert's moves."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull

from mrpp_env.config import STOP_ACTION, EnvConfig
from mrpp_env.geometry import (
    ACTION_DIRECTIONS,
    inflated_polygons,
    obstacle_segments,
    point_rectangle_distance,
)
from mrpp_env.planner import (
    DistanceField,
    GridPlanner,
    VisibilityGraphPlanner,
    build_distance_field,
    expert_actions,
    fine_grid_reference_distance,
    move_collides,
)

W = 20.0
RADIUS = 0.2
CONFIG = EnvConfig()
INFLATION = CONFIG.robot_radius + CONFIG.planner_margin  # the env's default
SETTINGS = settings(
    max_examples=12,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)


# --------------------------------------------------------------------------- helpers


def random_obstacles(rng: np.random.Generator, count: int, map_type: str) -> np.ndarray:
    """(count, 5) rectangles 1/2/3 m × 0.5 m, as the env draws them."""
    if map_type == "simple":
        angle = rng.choice([0.0, math.pi / 2, math.pi], size=count, p=[0.25, 0.5, 0.25])
    else:
        angle = rng.uniform(0.0, 2 * math.pi, size=count)
    return np.column_stack(
        [
            rng.uniform(0.0, W, size=(count, 2)),
            rng.choice([1.0, 2.0, 3.0], size=count),
            np.full(count, 0.5),
            angle,
        ]
    )


def clear_of(points: np.ndarray, obstacles: np.ndarray, clearance: float) -> np.ndarray:
    """(K,) bool: at least ``clearance`` from every rectangle and wall."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    ok = np.all((points >= clearance) & (points <= W - clearance), axis=1)
    if len(obstacles):
        ok &= point_rectangle_distance(points, obstacles).min(axis=1) >= clearance
    return ok


def free_points(
    rng: np.random.Generator,
    obstacles: np.ndarray,
    count: int,
    clearance: float = RADIUS + 0.05,
    step: float | None = None,
) -> np.ndarray:
    """``count`` points with ``clearance`` (on a ``step`` lattice if given)."""
    out: list[np.ndarray] = []
    while sum(len(o) for o in out) < count:
        p = rng.uniform(0.0, W, size=(256, 2))
        if step is not None:
            p = np.round(p / step) * step
        out.append(p[clear_of(p, obstacles, clearance)])
    return np.concatenate(out)[:count]


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points p (..., 2) to segments a-b (..., 2)."""
    ab = b - a
    denom = np.maximum((ab * ab).sum(-1), 1e-300)
    t = np.clip(((p - a) * ab).sum(-1) / denom, 0.0, 1.0)
    return np.linalg.norm(a + t[..., None] * ab - p, axis=-1)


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


def world_strategy() -> st.SearchStrategy:
    return st.tuples(
        st.integers(0, 2**32 - 1), st.sampled_from(["simple", "complex"]), st.integers(20, 40)
    )


# ------------------------------------------------------------------------ exact cases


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


# ------------------------------------------------------------------- random worlds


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


# --------------------------------------------------------------------- the expert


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
