"""The own-trail local-map channel (``EnvConfig.trail_length``, beyond the paper): config,
values and ages, off-map points, reset, the env's trails, the default path unchanged,
data sets that store the trail, and the D4 symmetries acting on it."""

from __future__ import annotations

import numpy as np
import pytest
from rollout_support import replay_to, rollout_dataset, starts_record

import mrpp_env
from mrpp_env import EnvConfig
from mrpp_env.datasets.reader import Snapshot, check_history_arrays
from mrpp_env.datasets.shards import ShardError
from mrpp_env.datasets.symmetry import ELEMENTS, transform_observation, transform_snapshot
from mrpp_env.observation import assemble_observations, observation_space, trail_positions

SMALL = {"n_robots": 3, "n_obstacles": 6, "arena_size": 12.0, "lidar_rays": 64}


# ---------------------------------------------------------------------- config


def test_default_config_dict_has_no_trail_key_and_is_unchanged() -> None:
    data = EnvConfig().to_dict()
    assert "trail_length" not in data  # data set manifests and preset hashes unchanged
    assert EnvConfig.from_dict(data) == EnvConfig()
    assert EnvConfig().map_channels == 3


def test_trail_config_round_trips_and_is_validated() -> None:
    config = EnvConfig(trail_length=8)
    assert config.to_dict()["trail_length"] == 8
    assert EnvConfig.from_dict(config.to_dict()) == config
    assert config.map_channels == 4
    with pytest.raises(ValueError, match=r"EnvConfig.trail_length must be an integer >= 0"):
        EnvConfig(trail_length=-1)
    with pytest.raises(ValueError, match=r"EnvConfig.trail_length"):
        EnvConfig(trail_length=1.5)


# ---------------------------------------------------------------- observation


def _one_robot_observation(config: EnvConfig, trail: np.ndarray) -> np.ndarray:
    """Channel 3 of robot 0 at (6, 6) with a (T, 2) trail of world points."""
    positions = np.array([[6.0, 6.0]])
    team = assemble_observations(
        config,
        positions,
        np.array([[9.0, 9.0]]),
        np.array([True]),
        np.array([0]),
        np.full((1, config.lidar_rays), config.lidar_range, dtype=np.float32),
        np.zeros((1, 1), dtype=bool),
        trail[None],
    )
    assert team.local_map.shape == (1, 4, config.local_map_size, config.local_map_size)
    return team.local_map[0, 3]


def test_trail_channel_values_by_age_max_overwrite_and_off_map() -> None:
    config = EnvConfig(n_robots=1, trail_length=4, r_fov=2.0, local_map_size=8)  # 0.5 m cells
    trail = np.array(
        [
            [6.1, 6.1],  # age 1 -> cell (row 4, col 4), value 1
            [6.6, 6.1],  # age 2 -> (4, 5), value 0.75
            [6.1, 6.2],  # age 3 -> (4, 4) again: the newer 1.0 stays
            [9.0, 6.1],  # age 4 -> 3 m east, off the ±2 m map: not drawn
        ]
    )
    channel = _one_robot_observation(config, trail)
    expected = np.zeros((8, 8), dtype=np.float32)
    expected[4, 4] = 1.0
    expected[4, 5] = 0.75
    np.testing.assert_array_equal(channel, expected)
    # older first, then newer: the max keeps the newer value whatever the order
    channel = _one_robot_observation(config, trail[[3, 2, 1, 0]])
    assert channel[4, 4] == 0.75  # ages 2 (0.75) and 4 (0.25) share it: the larger stays
    assert channel[4, 5] == 0.5  # age 3


def test_missing_trail_points_are_not_drawn_and_trails_are_required() -> None:
    config = EnvConfig(n_robots=1, trail_length=3, r_fov=2.0, local_map_size=8)
    trail = np.array([[5.4, 6.0], [np.nan, np.nan], [np.nan, np.nan]])
    channel = _one_robot_observation(config, trail)
    assert np.count_nonzero(channel) == 1 and channel[4, 2] == 1.0  # x offset -0.6 m
    with pytest.raises(ValueError, match=r"trail_length=3 needs trails of shape \(1, 3, 2\)"):
        assemble_observations(
            config,
            np.array([[6.0, 6.0]]),
            np.array([[9.0, 9.0]]),
            np.array([True]),
            np.array([0]),
            np.full((1, config.lidar_rays), 5.0, dtype=np.float32),
            np.zeros((1, 1), dtype=bool),
        )


def test_trail_positions_newest_first_padded_with_nan() -> None:
    trajectories = [[np.array([0.0, 0.0]), np.array([1.0, 0.0]), np.array([2.0, 0.0])]]
    out = trail_positions(trajectories, np.array([0]), 4)
    np.testing.assert_array_equal(out[0, :2], [[1.0, 0.0], [0.0, 0.0]])  # not the current one
    assert np.isnan(out[0, 2:]).all()


def test_env_trail_is_empty_at_reset_then_follows_the_robot() -> None:
    env = mrpp_env.parallel_env(**SMALL, trail_length=3)
    assert env.observation_space("robot_0")["local_map"].shape == (4, 40, 40)
    observations, infos = env.reset(seed=3)
    assert not any(observations[a]["local_map"][3].any() for a in observations)
    assert np.isnan(env.trails).all()
    history = [env.positions]
    for _ in range(5):
        if not env.agents:
            break
        observations, _, _, _, infos = env.step({a: infos[a]["expert_action"] for a in env.agents})
        history.append(env.positions)
        trails = env.trails
        for k in range(3):  # age k+1: where the robot was k+1 steps ago (or NaN)
            age = len(history) - 2 - k
            want = history[age] if age >= 0 else np.full_like(history[0], np.nan)
            live = ~env.reached  # finished robots stop their trail
            np.testing.assert_array_equal(trails[live, k], want[live])
    env.reset(seed=4)
    assert np.isnan(env.trails).all()


def test_default_env_is_unchanged_by_the_option() -> None:
    """Channels 0-2 with a trail are the default env's maps bit for bit, and the default
    env keeps the paper's 3 channels (its determinism tests pin the rest)."""
    plain, trail = mrpp_env.parallel_env(**SMALL), mrpp_env.parallel_env(**SMALL, trail_length=5)
    assert observation_space(plain.config)["local_map"].shape == (3, 40, 40)
    obs_a, infos = plain.reset(seed=11)
    obs_b, _ = trail.reset(seed=11)
    for _ in range(8):
        for agent in obs_a:
            assert obs_a[agent]["local_map"].shape == (3, 40, 40)
            np.testing.assert_array_equal(obs_a[agent]["local_map"], obs_b[agent]["local_map"][:3])
            for key in ("lidar", "goal", "neighbor_mask", "neighbor_offset"):
                np.testing.assert_array_equal(obs_a[agent][key], obs_b[agent][key])
        if not plain.agents:
            break
        actions = {a: infos[a]["expert_action"] for a in plain.agents}
        obs_a, _, _, _, infos = plain.step(actions)
        obs_b, _, _, _, _ = trail.step(actions)


def test_team_env_has_the_trail_channel() -> None:
    team = mrpp_env.MRPPTeamEnv(**SMALL, trail_length=2)
    observation, _ = team.reset(seed=0)
    assert observation["local_map"].shape == (3, 4, 40, 40)
    assert team.observation_space["local_map"].shape == (3, 4, 40, 40)


# ------------------------------------------------------------------- data sets


def test_rollout_data_set_stores_trails_that_reassemble_the_env_maps(tmp_path) -> None:
    base = EnvConfig(**SMALL, trail_length=4, local_map_size=20)
    reader = rollout_dataset(tmp_path, base, 8, 4)
    assert reader.config.trail_length == 4
    checked = 0
    for split in ("train", "test", "val"):
        for index in range(reader.split_size(split)):
            snapshot = reader.snapshot(split, index)
            assert snapshot.trail.shape == (3, 4, 2)
            maps = snapshot.observations().local_map
            assert maps.shape == (len(snapshot.robot_ids), 4, 20, 20)
            _, observations, _ = replay_to(snapshot)
            for row, i in enumerate(snapshot.robot_ids):
                np.testing.assert_array_equal(maps[row], observations[f"robot_{i}"]["local_map"])
            checked += int(snapshot.step > 0)
    assert checked  # some snapshot had a trail to draw


def test_shard_trail_array_is_validated() -> None:
    arrays = {"labels": np.zeros((2, 3), dtype=np.int8)}
    check_history_arrays("x.shard", EnvConfig(), arrays)  # no trail, none wanted
    with pytest.raises(ShardError, match=r"x.shard: EnvConfig.trail_length=4 needs a trail"):
        check_history_arrays("x.shard", EnvConfig(n_robots=3, trail_length=4), arrays)
    arrays["trail"] = np.zeros((2, 3, 4, 2))
    check_history_arrays("x.shard", EnvConfig(n_robots=3, trail_length=4), arrays)
    with pytest.raises(ShardError, match=r"trail_length=0 needs no trail array, the shard has one"):
        check_history_arrays("x.shard", EnvConfig(n_robots=3), arrays)


def test_d4_symmetries_move_the_trail_cells_like_every_channel() -> None:
    config = EnvConfig(**SMALL, trail_length=6)
    starts = mrpp_env.generate_world(config, np.random.default_rng(5)).starts
    rng = np.random.default_rng(0)
    # off-lattice points: none lies on a cell border, where the two transforms may differ
    trails = starts[:, None, :] + rng.uniform(-1.7, 1.7, size=(config.n_robots, 6, 2))
    trails[0, 4:] = np.nan  # a robot with fewer past steps
    layout, record = starts_record(config, 5, trails=trails)
    snapshot = Snapshot(config=config, world=0, obstacles=layout.obstacles, step=0, **record)
    observed = snapshot.observations()
    assert observed.local_map[:, 3].any()
    for g in ELEMENTS:
        from_state = transform_snapshot(snapshot, g).observations().local_map[:, 3]
        from_arrays = transform_observation(observed, g).local_map[:, 3]
        np.testing.assert_array_equal(from_state, from_arrays, err_msg=g.name)
        assert np.count_nonzero(from_state) == np.count_nonzero(observed.local_map[:, 3])
