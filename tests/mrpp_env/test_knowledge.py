"""The knowing expert (``EnvConfig.expert_knowledge``, :mod:`mrpp_env.knowledge`).

World: one robot west of a 12 m wall across its way to the goal, 7 m away (beyond its
5 m lidar). The global expert starts round the wall at once; the ``own`` expert heads
straight for the goal until its lidar hits the wall, then plans round it; driven back
out of range, ``own`` forgets the wall (straight again) and ``own-memory`` remembers it
(the global expert's move).
"""

from __future__ import annotations

import numpy as np
import pytest

from mrpp_env import EnvConfig, WorldLayout
from mrpp_env.datasets import generate_dataset
from mrpp_env.env import MRPPParallelEnv
from mrpp_env.knowledge import knowing_expert_action, obstacles_hit

EAST, WEST = 0, 4
CONFIG = EnvConfig(
    arena_size=20.0,
    n_robots=1,
    n_obstacles=1,
    lidar_rays=90,
    goal_observation="exact",
    max_cycles=40,
    physics_substeps=4,
    settle_substeps=1,
)
LAYOUT = WorldLayout(
    np.array([[10.0, 10.0, 12.0, 0.5, np.pi / 2]]),  # x = 10, y from 4 to 16
    np.array([[3.0, 10.0]]),
    np.array([[17.0, 10.0]]),
)


def _labels(knowledge: str, moves: list[int]) -> list[int]:
    """The robot's label after reset and after each scripted move."""
    env = MRPPParallelEnv(CONFIG.replace(expert_knowledge=knowledge))
    _, infos = env.reset(seed=0, options={"layout": LAYOUT})
    labels = [infos["robot_0"]["expert_action"]]
    for move in moves:
        _, _, _, _, infos = env.step({"robot_0": move})
        labels.append(infos["robot_0"]["expert_action"])
    return labels


def test_own_view_expert_heads_straight_until_it_sees_the_wall_and_memory_keeps_it() -> None:
    moves = [EAST] * 6 + [WEST] * 6  # to x = 6 (the wall 3.75 m off) and back to x = 3
    full, own, memory = (_labels(k, moves) for k in ("full", "own", "own-memory"))
    assert full[0] != EAST  # the global expert goes round from the start
    assert own[0] == EAST and memory[0] == EAST  # nothing seen yet
    assert own[6] == full[6] and memory[6] == full[6]  # the wall seen: known whole
    assert own[-1] == EAST  # out of range again: the memoryless view forgot it
    assert memory[-1] == full[-1] != EAST  # the memory still plans round it


def test_memory_is_the_union_of_every_scan_and_labels_follow_it() -> None:
    env = MRPPParallelEnv(CONFIG.replace(expert_knowledge="own-memory"))
    obs, infos = env.reset(seed=0, options={"layout": LAYOUT})
    union = np.zeros(1, dtype=bool)
    for move in [EAST] * 6 + [WEST] * 6:
        union |= obstacles_hit(env._positions[0], obs["robot_0"]["lidar"], LAYOUT.obstacles, CONFIG)
        assert np.array_equal(env._knowing.known[0], union)
        expected = knowing_expert_action(
            env._positions[0], LAYOUT.goals[0], LAYOUT.obstacles[union], CONFIG
        )
        assert infos["robot_0"]["expert_action"] == expected
        obs, _, _, _, infos = env.step({"robot_0": move})
    assert union.all()


def test_full_is_the_default_and_changes_only_the_labels() -> None:
    assert "expert_knowledge" not in EnvConfig().to_dict()
    assert EnvConfig().replace(expert_knowledge="own").to_dict()["expert_knowledge"] == "own"
    assert (
        EnvConfig.from_dict(EnvConfig(expert_knowledge="own").to_dict()).expert_knowledge == "own"
    )
    envs = [MRPPParallelEnv(CONFIG.replace(expert_knowledge=k)) for k in ("full", "own")]
    (obs_a, info_a), (obs_b, info_b) = (e.reset(seed=0, options={"layout": LAYOUT}) for e in envs)
    for key in obs_a["robot_0"]:
        assert np.array_equal(obs_a["robot_0"][key], obs_b["robot_0"][key]), key
    assert info_a["robot_0"]["distance_to_goal"] == info_b["robot_0"]["distance_to_goal"]
    assert info_a["robot_0"]["expert_action"] != info_b["robot_0"]["expert_action"]


def test_bad_knowledge_and_data_sets_are_clear_errors(tmp_path) -> None:
    with pytest.raises(ValueError, match="EnvConfig.expert_knowledge.*'partial'"):
        EnvConfig(expert_knowledge="partial")
    with pytest.raises(ValueError, match="base_config.expert_knowledge must be 'full'"):
        generate_dataset(
            "simple-grid", 4, tmp_path / "d", base_config=EnvConfig(expert_knowledge="own")
        )
    assert not (tmp_path / "d").exists()


def test_one_hop_knows_what_a_neighbour_sees() -> None:
    """A teammate 4 m east (within r_com) sees the wall: with ``1-hop`` the west robot
    plans round it before its own lidar reaches it; with ``own`` it heads straight."""
    layout = WorldLayout(
        LAYOUT.obstacles,
        np.array([[3.0, 10.0], [7.0, 10.0]]),
        np.array([[17.0, 10.0], [17.0, 2.0]]),
    )
    labels = {}
    for knowledge in ("full", "own", "1-hop", "1-hop-memory"):
        env = MRPPParallelEnv(CONFIG.replace(n_robots=2, expert_knowledge=knowledge))
        _, infos = env.reset(seed=0, options={"layout": layout})
        labels[knowledge] = infos["robot_0"]["expert_action"]
    assert labels["own"] == EAST
    assert labels["1-hop"] == labels["1-hop-memory"] == labels["full"] != EAST
