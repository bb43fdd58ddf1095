"""EnvConfig and RewardConfig validation: every bad value, every config too big for memory
and every config world generation cannot satisfy is a ValueError naming the field, at once."""

from __future__ import annotations

import time

import numpy as np
import pytest

import mrpp_env
from mrpp_env import EnvConfig, RewardConfig, limits


@pytest.mark.parametrize(
    ("reward", "message"),
    [
        ({"bonus": 1}, r"EnvConfig\.reward .*unknown: \['bonus'\].*got \{'bonus': 1\}"),
        (5, r"EnvConfig\.reward must be a RewardConfig or a dict.* got 5"),
        ({1: 2.0}, r"EnvConfig\.reward must be a RewardConfig or a dict"),
        ({"goal": -1.0}, r"RewardConfig\.goal .* got -1\.0"),
        ({"time": "x"}, r"RewardConfig\.time .* got 'x'"),
    ],
)
def test_bad_reward_override_names_the_field(reward, message) -> None:
    with pytest.raises(ValueError, match=message):
        EnvConfig().replace(reward=reward)
    with pytest.raises(ValueError, match=message):
        EnvConfig.from_dict({"reward": reward})


def test_reward_override_as_dict_or_config() -> None:
    assert EnvConfig().replace(reward={"goal": 2.0}).reward == RewardConfig(goal=2.0)
    assert EnvConfig().replace(reward=RewardConfig(time=0.0)).reward.time == 0.0
    config = EnvConfig(reward=RewardConfig(collision=1.0))
    assert EnvConfig.from_dict(config.to_dict()) == config


# ----------------------------------------------------------------- derived bounds

DERIVED = [
    # the case: the user set only arena_size; goal_tolerance keeps its default
    (
        {"arena_size": 1.0},
        r"EnvConfig\.goal_tolerance must be a finite number > 0\.0 and <= \(arena_size - "
        r"2·\(robot_radius \+ placement_clearance\)\) / 2 = 0\.25 \(arena_size = 1\.0, "
        r"robot_radius = 0\.2, placement_clearance = 0\.05\), got 0\.5 \(its default\)$",
    ),
    (
        {"robot_radius": 6.0},
        r"EnvConfig\.robot_radius must be .* <= arena_size / 4 = 5\.0 \(arena_size = 20\.0\), "
        r"got 6\.0$",
    ),
    (
        {"robot_radius": 2.0},
        r"EnvConfig\.grid_spacing must be a finite number > 2·robot_radius = 4\.0 "
        r"\(robot_radius = 2\.0\), got 3\.0 \(its default\)$",
    ),
    (
        {"arena_size": 0.8, "robot_radius": 0.1},
        r"EnvConfig\.l_step must be .* <= arena_size / 2 = 0\.4 \(arena_size = 0\.8\), "
        r"got 0\.5 \(its default\)$",
    ),
    (
        {"grid_resolution": 6.0},
        r"EnvConfig\.grid_resolution must be .* <= arena_size / 4 = 5\.0 "
        r"\(arena_size = 20\.0\), got 6\.0$",
    ),
]


@pytest.mark.parametrize(("overrides", "message"), DERIVED, ids=lambda v: str(v)[:40])
def test_derived_bound_names_the_fields_it_derives_from(overrides, message) -> None:
    with pytest.raises(ValueError, match=message):
        EnvConfig(**overrides)


# ----------------------------------------------------------------- infeasible / huge

HUGE = [
    ({"n_robots": 10**6}, r"EnvConfig\.n_robots=1000000 is too large.*N × N neighbour"),
    ({"lidar_rays": 10**8}, r"EnvConfig\.lidar_rays=100000000 is too large.*lidar"),
    ({"local_map_size": 100000}, r"EnvConfig\.local_map_size=100000 is too large.*local-map"),
    (
        {"arena_size": 1e5, "placement": "grid"},
        r"EnvConfig\.arena_size=100000\.0 is too large.*start lattice",
    ),
    (
        {"arena_size": 80.0, "planner": "grid", "grid_resolution": 0.001},
        r"EnvConfig\.grid_resolution=0\.001 is too large.*grid planner",
    ),
    (
        {"goal_tolerance": 1e6},
        r"EnvConfig\.goal_tolerance must be .* <= .* = 9\.75 \(arena_size = 20\.0, .*\), "
        r"got 1000000\.0",
    ),
    ({"obstacle_lengths": (1.0, -2.0)}, r"EnvConfig\.obstacle_lengths\[1\] .* got -2\.0"),
]


@pytest.mark.parametrize(("overrides", "message"), HUGE, ids=lambda v: str(v)[:40])
def test_huge_config_is_refused_at_once_naming_the_field(overrides, message) -> None:
    start = time.perf_counter()
    with pytest.raises(ValueError, match=message):
        EnvConfig(**overrides)
    with pytest.raises(ValueError, match=message):
        mrpp_env.parallel_env(**overrides)
    assert time.perf_counter() - start < 2.0


INFEASIBLE = [
    ({"n_obstacles": 2000}, r"EnvConfig\.n_obstacles=2000 is too many .*at most 173 obstacles"),
    ({"n_robots": 1000}, r"EnvConfig\.n_robots=1000 robots do not fit.*at most 5\d\d robots"),
    (
        {"n_robots": 60, "placement": "grid"},
        r"EnvConfig\.n_robots=60 exceeds the expected 4\d\.\d free points .*grid_spacing=3\.0",
    ),
]


@pytest.mark.parametrize(("overrides", "message"), INFEASIBLE, ids=lambda v: str(v)[:40])
def test_infeasible_world_generation_fails_fast_naming_the_field(overrides, message) -> None:
    config = EnvConfig(**overrides)  # a valid config: explicit layouts may still use it
    start = time.perf_counter()
    with pytest.raises(mrpp_env.WorldGenerationError, match=message):
        mrpp_env.generate_world(config, np.random.default_rng(0))
    if "n_robots" in overrides:  # the packing check also guards fixed-obstacle placement
        obstacles = mrpp_env.world.sample_obstacles(config, np.random.default_rng(0))
        with pytest.raises(mrpp_env.WorldGenerationError, match=message):
            mrpp_env.world.generate_placement(config, obstacles, np.random.default_rng(0))
    assert time.perf_counter() - start < 2.0


def test_attempts_exhausted_still_name_the_failing_step() -> None:
    """Past the up-front estimate, a crowded config fails after its attempts."""
    config = EnvConfig(n_obstacles=160, max_world_attempts=3)
    with pytest.raises(mrpp_env.WorldGenerationError, match="goal reachability: 3"):
        mrpp_env.generate_world(config, np.random.default_rng(0))


def test_big_but_feasible_world_passes_every_limit() -> None:
    """240 robots in an 80 m arena with 480 obstacles (the later performance case)."""
    for placement in ("random", "grid"):
        config = EnvConfig(n_robots=240, arena_size=80.0, n_obstacles=480, placement=placement)
        limits.check_generation_feasible(config)
        assert sum(b for b, _ in limits.memory_estimate(config).values()) < 2**30
    default = EnvConfig()
    limits.check_generation_feasible(default)
    assert limits.free_fraction(default, 0.3) == pytest.approx(0.8, abs=0.05)


def test_memory_estimate_counts_the_trail_channel() -> None:
    """The local-map term scales with ``map_channels``: the trail adds a fourth."""
    plain = limits.memory_estimate(EnvConfig())["local_map_size"]
    trail = limits.memory_estimate(EnvConfig(trail_length=10))["local_map_size"]
    assert trail[0] == pytest.approx(plain[0] * 4 / 3)
    assert trail[1].startswith("4·d²") and plain[1].startswith("3·d²")


def test_memory_limit_is_a_module_constant(monkeypatch) -> None:
    monkeypatch.setattr(limits, "MEMORY_LIMIT_BYTES", 2**20)
    with pytest.raises(ValueError, match=r"EnvConfig\.local_map_size=400 .* 0\.000977 GiB"):
        EnvConfig(local_map_size=400)
