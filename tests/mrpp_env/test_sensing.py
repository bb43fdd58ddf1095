"""Hand-built worlds with known lidar readings, map cells, goal vectors and neighbours."""

from __future__ import annotations

import numpy as np
import pytest

import mrpp_env
from mrpp_env.geometry import (
    inflated_polygons,
    obstacle_segments,
    point_rectangle_distance,
    rectangle_corners,
    wall_segments,
)
from mrpp_env.lidar import lidar_scan, lidar_scan_reference, line_of_sight
from mrpp_env.observation import goal_cells

WALL_X = np.array([[8.0, 5.0, 4.0, 0.5, np.pi / 2]])  # vertical wall, faces at x = 7.75, 8.25


def _scan(origins, discs, segments, rays=360, rng=5.0):
    return lidar_scan(np.asarray(origins), np.asarray(discs, float), 0.2, segments, rays, rng)


def test_lidar_known_distances() -> None:
    segments = np.concatenate([obstacle_segments(WALL_X), wall_segments(20.0)])
    discs = np.array([[5.0, 5.0], [5.0, 7.0], [15.0, 15.0]])
    ranges = _scan([0], discs, segments)[0]
    assert ranges[0] == pytest.approx(2.75, abs=1e-12)  # +x: wall face at 7.75
    assert ranges[90] == pytest.approx(2.0 - 0.2, abs=1e-12)  # +y: robot 1's disc
    assert ranges[180] == pytest.approx(5.0)  # -x: arena wall at 5 m is at max range
    assert ranges[270] == pytest.approx(5.0)  # -y: nothing within range (wall at 5 m)
    # 45 degrees: hits the wall face x = 7.75 at distance 2.75·sqrt(2) > 5 -> max range
    assert ranges[45] == pytest.approx(5.0)
    # 30 degrees: x = 7.75 at t = 2.75 / cos 30
    assert ranges[30] == pytest.approx(2.75 / np.cos(np.pi / 6), abs=1e-9)
    near_wall = _scan([0], [[1.0, 10.0]], wall_segments(20.0))[0]
    assert near_wall[180] == pytest.approx(1.0)


def test_lidar_matches_reference_with_odd_ray_counts() -> None:
    rng = np.random.default_rng(0)
    obstacles = np.column_stack(
        [
            rng.uniform(0, 20, (30, 2)),
            rng.choice([1.0, 2, 3], 30),
            np.full(30, 0.5),
            rng.uniform(0, 2 * np.pi, 30),
        ]
    )
    segments = np.concatenate([obstacle_segments(obstacles), wall_segments(20.0)])
    discs = rng.uniform(1, 19, (15, 2))
    for rays in (1, 7, 360, 1000):
        fast = lidar_scan(np.arange(15), discs, 0.2, segments, rays, 5.0)
        ref = lidar_scan_reference(np.arange(15), discs, 0.2, segments, rays, 5.0)
        np.testing.assert_allclose(fast, ref, atol=1e-9)


def test_line_of_sight_blocked_by_obstacle_only() -> None:
    points = np.array([[5.0, 5.0], [11.0, 5.0], [5.0, 9.0]])
    clear = line_of_sight(points, np.array([0, 0]), np.array([1, 2]), obstacle_segments(WALL_X))
    assert clear.tolist() == [False, True]


def test_geometry_helpers() -> None:
    corners = rectangle_corners(np.array([[1.0, 2.0, 2.0, 0.5, 0.0]]))[0]
    np.testing.assert_allclose(corners, [[0, 1.75], [2, 1.75], [2, 2.25], [0, 2.25]])
    d = point_rectangle_distance(
        np.array([[1.0, 2.0], [4.0, 2.0], [2.0 + 3, 2.25 + 4]]),
        np.array([[1.0, 2.0, 2.0, 0.5, 0.0]]),
    )[:, 0]
    np.testing.assert_allclose(d, [-0.25, 2.0, 5.0])
    octagon = inflated_polygons(np.array([[1.0, 2.0, 2.0, 0.5, 0.3]]), 0.2)[0]
    # every octagon vertex lies at 0.2 / cos(22.5°) from the rectangle, outside it
    dist = point_rectangle_distance(octagon, np.array([[1.0, 2.0, 2.0, 0.5, 0.3]]))[:, 0]
    np.testing.assert_allclose(dist, 0.2 / np.cos(np.pi / 8))


def _env_at(starts, goals, obstacles=None, **cfg):
    obstacles = np.zeros((0, 5)) if obstacles is None else obstacles
    env = mrpp_env.parallel_env(n_robots=len(starts), n_obstacles=len(obstacles), **cfg)
    layout = mrpp_env.WorldLayout(obstacles, np.asarray(starts, float), np.asarray(goals, float))
    obs, infos = env.reset(options={"layout": layout})
    return env, obs, infos


def test_local_map_channels_goal_and_neighbours() -> None:
    starts = [[5.0, 5.0], [6.0, 6.0], [11.0, 5.0], [5.0, 9.8]]
    goals = [[5.6, 4.3], [18.0, 6.0], [11.0, 18.0], [1.0, 9.8]]
    env, obs, _ = _env_at(starts, goals, WALL_X)
    o = obs["robot_0"]
    cell = 0.25
    # goal inside the FOV: exact vector, its own cell (col = floor((dx+5)/0.25))
    np.testing.assert_allclose(o["goal"], [0.6, -0.7], atol=1e-6)
    assert o["local_map"][2].sum() == 1
    assert o["local_map"][2, int((-0.7 + 5) / cell), int((0.6 + 5) / cell)] == 1
    # robot 1 at (+1, +1) is visible; robot 2 behind the wall is not; robot 3 at 4.8 m
    visible = np.argwhere(o["local_map"][1] == 1).tolist()
    assert sorted(visible) == sorted([[int(6.0 / cell), int(6.0 / cell)], [int(9.8 / cell), 20]])
    # neighbours within r_com = 5 (no line of sight needed): robots 1 and 3, not 2 (6 m)
    np.testing.assert_array_equal(o["neighbor_mask"], [0, 1, 0, 1])
    np.testing.assert_allclose(o["neighbor_offset"][1], [1.0, 1.0])
    np.testing.assert_allclose(o["neighbor_offset"][2], [0.0, 0.0])
    # wall face 2.75 m east: lidar hits mark channel 0 at column floor(7.75/0.25) = 31
    assert o["local_map"][0, 20, 31] == 1
    # goal far away: direction only, length r_fov, and the border cell along the bearing
    far = obs["robot_1"]
    np.testing.assert_allclose(far["goal"], [5.0, 0.0], atol=1e-6)
    assert far["local_map"][2, 20, 39] == 1
    assert env.observation_space("robot_0").contains(o)


def test_goal_cells_border_projection() -> None:
    cells = goal_cells(np.array([[100.0, 100.0], [-100.0, 0.0], [0.0, -4.99], [3.6, 3.6]]), 5.0, 40)
    assert cells.tolist() == [[39, 39], [0, 20], [20, 0], [39, 39]]


def test_fov_arc_option_marks_max_range_end_points() -> None:
    _, plain, _ = _env_at([[10.0, 10.0]], [[12.0, 10.0]])
    _, arc, _ = _env_at([[10.0, 10.0]], [[12.0, 10.0]], map_fov_arc=True)
    assert plain["robot_0"]["local_map"][0].sum() == 0
    ring = arc["robot_0"]["local_map"][0]
    assert ring.sum() > 100 and ring[20, 20] == 0 and ring[20, 39] == 1


def test_expert_labels_and_geodesic_in_open_space() -> None:
    env, _, infos = _env_at([[5.0, 5.0], [10.0, 10.0]], [[9.0, 5.0], [10.0, 6.0]])
    assert infos["robot_0"]["expert_action"] == 0  # east
    assert infos["robot_1"]["expert_action"] == 6  # south
    assert infos["robot_0"]["distance_to_goal"] == pytest.approx(4.0)


def test_expert_goes_around_a_wall() -> None:
    # wall between start and goal; expert goes north or south around it, never into it
    env, _, infos = _env_at([[6.0, 5.0]], [[10.0, 5.0]], WALL_X)
    assert infos["robot_0"]["distance_to_goal"] > 4.0 + 1.0
    metrics = mrpp_env.run_episode(env, options={"layout": env.layout})
    assert metrics.success_rate == 1.0 and metrics.collisions_per_robot == 0


def test_ray_directions_are_cached_read_only_and_exact() -> None:
    from mrpp_env.lidar import ray_directions

    cos_t, sin_t = ray_directions(7)
    assert ray_directions(7)[0] is cos_t  # computed once per ray count
    angles = np.arange(7, dtype=np.float64) * (2.0 * np.pi / 7)
    assert np.array_equal(cos_t, np.cos(angles)) and np.array_equal(sin_t, np.sin(angles))
    with pytest.raises(ValueError, match="read-only"):
        cos_t[0] = 2.0


def test_physics_positions_and_moves_match_pymunk_bodies() -> None:
    from mrpp_env.physics import PhysicsWorld

    world = PhysicsWorld(np.zeros((0, 5)), 10.0, 0.2, np.array([[2.0, 2.0], [5.0, 5.0]]))
    positions, collided = world.step(np.array([[0.3, 0.0], [0.0, -0.2]]))
    bodies = np.array([tuple(b.position) for b in world._bodies])
    assert np.array_equal(positions, bodies) and not collided.any()
    assert np.allclose(positions, [[2.3, 2.0], [5.0, 4.8]], atol=1e-9)
    assert all(tuple(b.velocity) == (0.0, 0.0) for b in world._bodies)
