"""reset(options={"layout": ...}) refuses physically impossible layouts, naming the robot
or obstacle; every layout the generator draws passes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import mrpp_env
from mrpp_env import EnvConfig, LayoutError, WorldLayout, validate_layout
from mrpp_env.world import generate_placement

WALL = [10.0, 10.0, 3.0, 0.5, 0.0]  # x in [8.5, 11.5], y in [9.75, 10.25]
BOX = [  # four walls around (10, 10): a walled-off pocket, inner free square ±0.75 m
    [10.0, 11.0, 3.0, 0.5, 0.0],
    [10.0, 9.0, 3.0, 0.5, 0.0],
    [9.0, 10.0, 3.0, 0.5, math.pi / 2],
    [11.0, 10.0, 3.0, 0.5, math.pi / 2],
]


def _reset(starts, goals, obstacles=(), **options):
    obstacles = np.asarray(obstacles, dtype=np.float64).reshape(-1, 5)
    env = mrpp_env.parallel_env(n_robots=len(starts), n_obstacles=len(obstacles))
    layout = WorldLayout(obstacles, np.asarray(starts, float), np.asarray(goals, float))
    return env, env.reset(options={"layout": layout, **options})


OK_STARTS = [[3.0, 3.0], [3.0, 17.0]]
OK_GOALS = [[17.0, 3.0], [17.0, 17.0]]

IMPOSSIBLE = {
    "start inside an obstacle": (
        [[10.0, 10.0], [3.0, 17.0]],
        OK_GOALS,
        [WALL],
        r"robot 0's start \[10\.0, 10\.0\] lies 0\.25 m deep inside obstacle 0",
    ),
    "start 15 cm deep into an obstacle": (
        [[3.0, 3.0], [11.5 + 0.2 - 0.15, 10.0]],  # disc reaches 15 cm into the wall's end
        OK_GOALS,
        [WALL],
        r"robot 1's start .* from obstacle 0, .*overlaps it by 0\.15 m",
    ),
    "start 15 cm deep into the arena wall": (
        [[3.0, 3.0], [0.05, 3.0]],
        OK_GOALS,
        [WALL],
        None,  # outside [r, W - r]: refused by check_compatible (robot 1), always
    ),
    "goal inside an obstacle": (
        OK_STARTS,
        [[17.0, 3.0], [11.0, 10.1]],
        [WALL],
        r"robot 1's goal \[11\.0, 10\.1\] lies .* deep inside obstacle 0",
    ),
    "two starts 0.1 m apart": (
        [[3.0, 3.0], [3.1, 3.0]],
        OK_GOALS,
        [WALL],
        r"robots 0 and 1 start 0\.1 m apart",
    ),
    "start == goal": (
        OK_STARTS,
        [[17.0, 3.0], [3.0, 17.0]],
        [WALL],
        r"robot 1 starts at its goal: \|goal - start\| = 0 m <= goal_tolerance = 0\.5",
    ),
    "walled-off goal": (
        OK_STARTS,
        [[17.0, 3.0], [10.0, 10.0]],
        BOX,
        r"robot 1's goal \[10\.0, 10\.0\] is unreachable .*distance_to_goal = inf",
    ),
}


@pytest.mark.parametrize("case", sorted(IMPOSSIBLE))
def test_impossible_layout_is_refused_naming_robot_and_obstacle(case) -> None:
    starts, goals, obstacles, message = IMPOSSIBLE[case]
    with pytest.raises(
        LayoutError, match=message or r"starts\[1\] .*\(robot 1\) lies outside the arena"
    ) as e:
        _reset(starts, goals, obstacles)
    assert isinstance(e.value, ValueError)
    if message is not None:  # the opt-out is named, and works
        assert "validate_layout': False" in str(e.value)
        env, (obs, infos) = _reset(starts, goals, obstacles, validate_layout=False)
        assert sorted(obs) == env.possible_agents
        env.step({a: 8 for a in env.agents})


@pytest.mark.parametrize(
    ("length", "width", "message"),
    [(-1.0, 0.5, "length -1.0"), (2.0, 0.0, "width 0.0"), (0.0, 0.0, "length 0.0")],
)
def test_obstacle_sizes_must_be_positive(length, width, message) -> None:
    obstacles = [WALL, [5.0, 5.0, length, width, 0.0]]
    with pytest.raises(LayoutError, match=rf"obstacles\[1\] must have length > 0.*{message}"):
        WorldLayout(np.array(obstacles), np.array(OK_STARTS), np.array(OK_GOALS))


def test_contact_within_the_physics_tolerance_is_accepted() -> None:
    # Touching discs and a disc touching a wall face, each 5 mm deep: states the physics
    # itself produces (penetration < 1 cm), so a replayed state is accepted.
    starts = [[3.0, 3.0], [3.395, 3.0], [11.5 + 0.195, 10.0]]
    goals = [[17.0, 3.0], [17.0, 17.0], [15.0, 15.0]]
    env, (obs, _) = _reset(starts, goals, [WALL])
    assert len(obs) == 3


def test_validate_layout_is_public_and_builds_the_field_itself() -> None:
    config = EnvConfig(n_robots=2, n_obstacles=1)
    good = WorldLayout(np.array([WALL]), np.array(OK_STARTS), np.array(OK_GOALS))
    validate_layout(good, config)
    bad = WorldLayout(np.array([WALL]), np.array(OK_STARTS), np.array([[17, 3], [10, 10]]))
    with pytest.raises(LayoutError, match="robot 1's goal"):
        validate_layout(bad, config)
    with pytest.raises(ValueError, match="validate_layout.*bool"):
        mrpp_env.parallel_env(config).reset(options={"layout": good, "validate_layout": 0})


SETTINGS = [(m, p) for m in ("simple", "complex") for p in ("random", "grid")]


@pytest.mark.parametrize(("map_type", "placement"), SETTINGS)
def test_every_generated_world_passes(map_type, placement) -> None:
    """Datasets replay generated layouts through the validated path."""
    for clearance in (0.05, 0.0):
        config = EnvConfig(
            map_type=map_type, placement=placement, placement_clearance=clearance, n_obstacles=40
        )
        rng = np.random.default_rng([7, len(map_type), len(placement)])
        for _ in range(6):
            layout = mrpp_env.generate_world(config, rng)
            validate_layout(layout, config)
            again, _ = generate_placement(config, layout.obstacles, rng)
            validate_layout(again, config)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1),
    map_type=st.sampled_from(["simple", "complex"]),
    placement=st.sampled_from(["random", "grid"]),
    n_robots=st.integers(1, 12),
    n_obstacles=st.integers(0, 40),
    clearance=st.sampled_from([0.0, 0.01, 0.05]),
    radius=st.sampled_from([0.1, 0.2, 0.3]),
    planner=st.sampled_from(["visibility", "grid"]),
)
def test_generated_layouts_pass_validation_property(
    seed, map_type, placement, n_robots, n_obstacles, clearance, radius, planner
) -> None:
    config = EnvConfig(
        map_type=map_type,
        placement=placement,
        n_robots=n_robots,
        n_obstacles=n_obstacles,
        placement_clearance=clearance,
        robot_radius=radius,
        planner=planner,
        grid_resolution=0.1,
        max_world_attempts=20,
    )
    try:
        layout = mrpp_env.generate_world(config, np.random.default_rng(seed))
    except mrpp_env.WorldGenerationError:
        return  # a rare unlucky draw of a crowded config; nothing to replay
    validate_layout(layout, config)
