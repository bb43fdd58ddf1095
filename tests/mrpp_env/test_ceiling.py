"""Tests of :mod:`mrpp_env.datasets.ceiling` and the goal channel's decoding."""

from __future__ import annotations

import numpy as np
import pytest

import mrpp_env
from mrpp_env import EnvConfig
from mrpp_env.datasets import DatasetReader, generate_dataset
from mrpp_env.datasets.ceiling import hits_by_obstacle, information_ceiling
from mrpp_env.datasets.stats import dataset_stats
from mrpp_env.observation import decode_goal_channel

BASE = EnvConfig(n_robots=5, n_obstacles=12)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("ceiling")
    generate_dataset("complex-grid", 40, root, base_config=BASE, progress=False)
    return root


def test_full_map_with_the_exact_goal_recovers_every_label(data):
    """The pipeline is the expert's own: knowing everything, it agrees 100 %."""
    report = information_ceiling(data, "test", labels=40)
    assert report.labels >= 20
    full = report.agreement["full/exact"]
    assert full["accuracy"]["value"] == 1.0 and full["regret_m"]["value"] == 0.0
    own = report.agreement["own/exact"]["accuracy"]["value"]
    assert own < 1.0  # partial knowledge loses some labels in cluttered worlds
    assert report.agreement["1-hop/exact"]["accuracy"]["value"] >= own - 0.05
    assert set(report.agreement) == {
        f"{k}/{g}" for k in ("own", "1-hop", "2-hop", "full") for g in ("exact", "observed")
    }


def test_ceiling_is_deterministic_and_in_the_stats(data):
    a = information_ceiling(data, "test", labels=15, seed=3).to_json()
    b = information_ceiling(data, "test", labels=15, seed=3).to_json()
    assert a == b
    stats = dataset_stats(data, ceiling_labels=15)
    assert stats["ceiling"]["labels"] >= 15
    ties = stats["splits"]["train"]["runner_up_within_m"]
    assert 0.0 <= ties["0.02"] <= ties["0.05"] <= 1.0


def test_lidar_hits_name_the_obstacle_seen():
    """A robot next to a single obstacle sees exactly that one, not one behind a wall."""
    cfg = EnvConfig(n_robots=1, n_obstacles=2, arena_size=20.0)
    obstacles = np.array([[10.0, 11.0, 2.0, 0.5, 0.0], [10.0, 19.0, 2.0, 0.5, 0.0]])
    layout = mrpp_env.WorldLayout(obstacles, [[10.0, 10.0]], [[2.0, 2.0]])
    env = mrpp_env.parallel_env(cfg)
    obs, _ = env.reset(options={"layout": layout})
    reader_like = type(
        "S",
        (),
        {
            "config": cfg,
            "lidar": obs["robot_0"]["lidar"][None],
            "positions": np.array([[10.0, 10.0]]),
            "obstacles": obstacles,
        },
    )
    np.testing.assert_array_equal(hits_by_obstacle(reader_like, 0), [True, False])


@pytest.mark.parametrize("mode", ["clipped", "exact"])
def test_goal_channel_decodes_to_what_the_policy_knows(mode):
    cfg = EnvConfig(goal_observation=mode)
    env = mrpp_env.parallel_env(cfg)
    obs, _ = env.reset(seed=5)
    for i, agent in enumerate(env.possible_agents):
        true = env.goals[i] - env.positions[i]
        decoded = decode_goal_channel(obs[agent]["local_map"][2], cfg)
        dist = np.hypot(*true)
        cell = cfg.map_cell_size
        if dist <= cfg.r_fov:  # inside the FOV: the goal's own cell
            assert np.hypot(*(decoded - true)) <= cell / np.sqrt(2) + 1e-9
        else:
            bearing = np.arctan2(true[1], true[0]) - np.arctan2(decoded[1], decoded[0])
            assert abs(np.angle(np.exp(1j * bearing))) < 0.1  # the border cell's bearing
            if mode == "exact":
                assert np.hypot(*decoded) == pytest.approx(dist, rel=1e-5)
                np.testing.assert_allclose(obs[agent]["goal"], true, rtol=1e-5)
            else:
                assert np.hypot(*decoded) <= cfg.r_fov * np.sqrt(2)
                assert np.hypot(*obs[agent]["goal"]) <= cfg.r_fov + 1e-5


def test_exact_goal_observation_is_in_the_space_and_clipped_is_unchanged():
    exact = mrpp_env.parallel_env(goal_observation="exact")
    obs, _ = exact.reset(seed=2)
    for agent, o in obs.items():
        assert exact.observation_space(agent).contains(o)
    clipped = mrpp_env.parallel_env()
    a, _ = clipped.reset(seed=2)
    values = np.unique(np.concatenate([o["local_map"][2].ravel() for o in a.values()]))
    np.testing.assert_array_equal(values, [0.0, 1.0])
    with pytest.raises(ValueError, match="goal_observation"):
        EnvConfig(goal_observation="fuzzy")


def test_reader_sees_the_config_option(tmp_path):
    base = EnvConfig(n_robots=4, n_obstacles=8, goal_observation="exact")
    generate_dataset("simple-random", 10, tmp_path, base_config=base, progress=False)
    assert DatasetReader(tmp_path).config.goal_observation == "exact"
