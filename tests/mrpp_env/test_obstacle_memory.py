"""The obstacle memory (``EnvConfig.memory_scale``, beyond the paper): config, what is
remembered (obstacle hits, never robots), the channel at ``S`` times the cell size, a
wall kept after it is out of range, the default path unchanged, data sets that store it
and the D4 symmetries acting on it."""

from __future__ import annotations

import numpy as np
import pytest
from rollout_support import replay_to, rollout_dataset, starts_record

import mrpp_env
from mrpp_env import EnvConfig, WorldLayout, obstacle_memory
from mrpp_env.datasets.reader import Snapshot, check_history_arrays
from mrpp_env.datasets.shards import ShardError
from mrpp_env.datasets.sources import snapshot_builder
from mrpp_env.datasets.symmetry import ELEMENTS, transform_observation, transform_snapshot

SMALL = {"n_robots": 3, "n_obstacles": 6, "arena_size": 12.0, "lidar_rays": 64}
# one robot west of a north-south wall (x in [14.75, 15.25], y in [8, 12]), 20 m arena
LONE = EnvConfig(
    arena_size=20.0,
    n_obstacles=1,
    n_robots=1,
    lidar_rays=64,
    memory_scale=2,
    max_cycles=30,
    physics_substeps=4,
    settle_substeps=1,
)
WALL = np.array([[15.0, 10.0, 4.0, 0.5, np.pi / 2]])
WEST = 4  # action: a 0.5 m step towards -x


def _lone(x: float) -> WorldLayout:
    return WorldLayout(WALL, np.array([[x, 10.0]]), np.array([[1.0, 10.0]]))


def test_config_channels_grid_and_default_dict() -> None:
    assert "memory_scale" not in EnvConfig().to_dict()  # manifests and hashes unchanged
    assert EnvConfig().memory_channel is None and EnvConfig().map_channels == 3
    config = EnvConfig(memory_scale=2)
    assert (config.map_channels, config.memory_channel) == (4, 3)
    both = EnvConfig(memory_scale=2, trail_length=3)
    assert (both.map_channels, both.trail_channel, both.memory_channel) == (5, 3, 4)
    assert config.to_dict()["memory_scale"] == 2
    assert EnvConfig.from_dict(config.to_dict()) == config
    assert config.memory_grid_size == 80  # 20 m / 0.25 m
    assert EnvConfig(arena_size=10.1, memory_scale=1).memory_grid_size == 41  # tiles 10.1 m
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match=r"EnvConfig.memory_scale"):
            EnvConfig(memory_scale=bad)


def test_memory_estimate_names_the_field() -> None:
    with pytest.raises(ValueError, match=r"EnvConfig.memory_scale=1 is too large"):
        EnvConfig(memory_scale=1, arena_size=2000.0, n_robots=600, local_map_size=400, r_fov=5.0)


def test_remember_marks_obstacle_hits_and_never_a_robot() -> None:
    config = LONE.replace(n_robots=2)
    builder = snapshot_builder(config, WALL)
    positions = np.array([[13.0, 10.0], [13.0, 11.0]])  # the teammate in line of sight, 1 m away
    lidar, _ = builder.sense(positions, np.ones(2, dtype=bool), np.array([0]))
    memory = obstacle_memory.empty(config)
    obstacle_memory.remember(memory, config, positions, np.array([0]), lidar)
    assert not memory[1].any()  # only the scanner remembers
    rows, cols = np.nonzero(memory[0])
    cell = config.arena_size / config.memory_grid_size
    centres = np.stack([(cols + 0.5) * cell, (rows + 0.5) * cell], axis=1)
    on_wall = np.abs(centres[:, 0] - 14.75) <= cell  # the wall's west face
    assert on_wall.all(), centres[~on_wall]
    assert on_wall.sum() >= 5
    hits_near_teammate = np.hypot(*(centres - positions[1]).T) < 0.5
    assert not hits_near_teammate.any()  # the rays that ended on the teammate


def test_the_wall_stays_on_the_memory_channel_after_it_is_out_of_range() -> None:
    env = mrpp_env.parallel_env(LONE)
    assert env.observation_space("robot_0")["local_map"].shape == (4, 40, 40)
    observations, _ = env.reset(options={"layout": _lone(13.0)})  # 1.75 m from the wall
    first = observations["robot_0"]["local_map"]
    assert first[0].any() and first[3].any()
    for _ in range(8):  # 4 m west: 5.75 m from the wall, beyond lidar_range = 5 m
        observations, *_ = env.step({"robot_0": WEST})
    local_map = observations["robot_0"]["local_map"]
    x = env.positions[0, 0]
    assert x == pytest.approx(9.0)  # 9 m from the arena's west wall, 10 m from the others
    assert not local_map[0].any()  # the lidar sees nothing now
    # the memory map: cells of 0.5 m over +-10 m; the wall face is 5.75 m east
    cols = np.flatnonzero(local_map[3].any(axis=0))
    offsets_east = (cols + 0.5) * 0.5 - 10.0
    assert len(cols) and np.abs(offsets_east - (14.75 - x)).max() <= 0.5
    np.testing.assert_array_equal(env.memory[0], _memory_of_the_first_scan_and_more(env))
    env.reset(options={"layout": _lone(7.0)})  # 7.75 m away: a new episode forgets
    assert not env.memory.any()


def _memory_of_the_first_scan_and_more(env) -> np.ndarray:
    """The memory only grows: it holds the first scan's hits (checked by re-sensing)."""
    builder = snapshot_builder(env.config, WALL)
    start = np.array([[13.0, 10.0]])
    lidar, _ = builder.sense(start, np.ones(1, dtype=bool), np.array([0]))
    first = obstacle_memory.empty(env.config)
    obstacle_memory.remember(first, env.config, start, np.array([0]), lidar)
    assert (env.memory[0] | first[0]).sum() == env.memory[0].sum()
    return env.memory[0]


def test_default_env_is_unchanged_by_the_option() -> None:
    plain = mrpp_env.parallel_env(**SMALL)
    memory = mrpp_env.parallel_env(**SMALL, memory_scale=3)
    obs_a, infos = plain.reset(seed=11)
    obs_b, _ = memory.reset(seed=11)
    for _ in range(8):
        for agent in obs_a:
            np.testing.assert_array_equal(obs_a[agent]["local_map"], obs_b[agent]["local_map"][:3])
            np.testing.assert_array_equal(obs_a[agent]["lidar"], obs_b[agent]["lidar"])
        if not plain.agents:
            break
        actions = {a: infos[a]["expert_action"] for a in plain.agents}
        obs_a, _, _, _, infos = plain.step(actions)
        obs_b, _, _, _, _ = memory.step(actions)
    assert plain.memory.shape == (3, 0, 0)


def test_rollout_data_set_stores_memories_that_reassemble_the_env_maps(tmp_path) -> None:
    reader = rollout_dataset(tmp_path, EnvConfig(**SMALL, memory_scale=2, trail_length=2,
                                                 local_map_size=20), 6, 3)  # fmt: skip
    assert reader.config.memory_scale == 2
    grown = 0
    for split in ("train", "test", "val"):
        for index in range(reader.split_size(split)):
            snapshot = reader.snapshot(split, index)
            maps = snapshot.observations().local_map
            assert maps.shape == (len(snapshot.robot_ids), 5, 20, 20)
            env, observations, first = replay_to(snapshot)
            for row, i in enumerate(snapshot.robot_ids):
                np.testing.assert_array_equal(snapshot.memory[i], env.memory[i])
                np.testing.assert_array_equal(maps[row], observations[f"robot_{i}"]["local_map"])
            grown += int(snapshot.memory.sum() > first[snapshot.robot_ids].sum())
    assert grown  # some snapshot remembers more than its first scan


def test_shard_memory_array_is_validated() -> None:
    config = EnvConfig(n_robots=3, memory_scale=1, arena_size=4.0)  # G = 16: 32 bytes
    arrays = {"labels": np.zeros((2, 3), dtype=np.int8)}
    with pytest.raises(ShardError, match=r"x.shard: EnvConfig.memory_scale=1 needs a memory"):
        check_history_arrays("x.shard", config, arrays)
    arrays["memory"] = np.zeros((2, 3, 31), dtype=np.uint8)
    with pytest.raises(ShardError, match=r"shape \(2, 3, 32\), the shard has one of shape"):
        check_history_arrays("x.shard", config, arrays)
    arrays["memory"] = np.zeros((2, 3, 32), dtype=np.uint8)
    check_history_arrays("x.shard", config, arrays)
    with pytest.raises(ShardError, match=r"memory_scale=0 needs no memory array"):
        check_history_arrays("x.shard", EnvConfig(n_robots=3), arrays)


def test_pack_round_trips_and_checks_the_size() -> None:
    grid = np.random.default_rng(0).random((2, 3, 9, 9)) < 0.2
    np.testing.assert_array_equal(obstacle_memory.unpack(obstacle_memory.pack(grid), 9), grid)
    with pytest.raises(ValueError, match=r"grid size 8 has 8 bytes per robot, got 11"):
        obstacle_memory.unpack(obstacle_memory.pack(grid), 8)


def test_d4_symmetries_move_the_memory_like_every_channel() -> None:
    config = EnvConfig(**SMALL, memory_scale=2)
    layout, record = starts_record(config, 5)
    memory = obstacle_memory.unpack(record.pop("memory"), config.memory_grid_size)
    memory |= np.random.default_rng(1).random(memory.shape) < 0.05  # hits from "earlier"
    snapshot = Snapshot(config=config, world=0, obstacles=layout.obstacles, step=0,
                        memory=memory, **record)  # fmt: skip
    observed = snapshot.observations()
    assert observed.local_map[:, 3].any()
    for g in ELEMENTS:
        moved = transform_snapshot(snapshot, g)
        assert moved.memory.sum() == memory.sum()
        from_state = moved.observations().local_map[:, 3]
        from_arrays = transform_observation(observed, g).local_map[:, 3]
        np.testing.assert_array_equal(from_state, from_arrays, err_msg=g.name)
