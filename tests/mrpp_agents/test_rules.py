"""Tests of :mod:`mrpp_agents.policies.rules`: the greedy rule baselines."""

from __future__ import annotations

import numpy as np
import pytest

import mrpp_env
from mrpp_agents import make_policy
from mrpp_agents.policies.protocol import STOP_ACTION
from mrpp_agents.policies.rules import GreedyPolicy
from mrpp_env.config import EnvConfig
from mrpp_env.geometry import ACTION_DIRECTIONS

CFG = EnvConfig()


def observation(goal, lidar=None) -> dict[str, np.ndarray]:
    n = CFG.n_robots
    return {
        "local_map": np.zeros((3, 40, 40), np.float32),
        "lidar": np.full(CFG.lidar_rays, CFG.lidar_range, np.float32) if lidar is None else lidar,
        "goal": np.asarray(goal, np.float32),
        "neighbor_mask": np.zeros(n, np.float32),
        "neighbor_offset": np.zeros((n, 2), np.float32),
    }


def wall_ahead(direction_deg: float, distance: float) -> np.ndarray:
    """Lidar of a straight wall perpendicular to ``direction_deg`` at ``distance`` m."""
    angles = np.arange(CFG.lidar_rays) * 2 * np.pi / CFG.lidar_rays - np.deg2rad(direction_deg)
    cos = np.cos(angles)
    ranges = np.where(cos > 1e-9, distance / np.maximum(cos, 1e-9), np.inf)
    return np.minimum(ranges, CFG.lidar_range).astype(np.float32)


@pytest.mark.parametrize("bearing_deg", [0, 10, 44, 46, 90, 135, 200, 300, 359])
def test_greedy_moves_along_the_nearest_direction(bearing_deg):
    goal = 3.0 * np.array([np.cos(np.deg2rad(bearing_deg)), np.sin(np.deg2rad(bearing_deg))])
    action = int(np.argmax(GreedyPolicy().robot_scores(observation(goal))))
    expected = int(np.argmax(ACTION_DIRECTIONS[:STOP_ACTION] @ goal))
    assert action == expected
    gap = abs((bearing_deg - 45 * action + 180) % 360 - 180)
    assert gap <= 22.5 + 1e-9


def test_greedy_stops_inside_the_goal_tolerance_and_not_before():
    policy = GreedyPolicy()
    assert np.argmax(policy.robot_scores(observation([0.3, 0.1]))) == STOP_ACTION
    assert np.argmax(policy.robot_scores(observation([0.6, 0.0]))) == 0
    # stop is the last resort otherwise: ranked below every move
    scores = policy.robot_scores(observation([3.0, 0.0]))
    assert scores[STOP_ACTION] < scores[:STOP_ACTION].min()


def test_greedy_safe_skips_a_blocked_move_and_greedy_does_not():
    goal = [4.0, 0.0]  # straight east, through a wall 0.5 m ahead
    lidar = wall_ahead(0.0, 0.5)
    assert np.argmax(GreedyPolicy().robot_scores(observation(goal, lidar))) == 0
    safe = GreedyPolicy(safe=True).robot_scores(observation(goal, lidar))
    chosen = int(np.argmax(safe))
    assert chosen not in (0, 1, 7)  # every move with an eastward part hits the wall
    assert chosen in (2, 6)  # the best clear moves run along the wall
    # without the wall, greedy-safe is greedy
    free = GreedyPolicy(safe=True).robot_scores(observation(goal))
    assert int(np.argmax(free)) == 0


def test_greedy_safe_stops_when_boxed_in():
    lidar = np.full(CFG.lidar_rays, 0.3, np.float32)  # something 0.3 m away all round
    scores = GreedyPolicy(safe=True).robot_scores(observation([4.0, 1.0], lidar))
    assert np.argmax(scores) == STOP_ACTION


def test_registry_builds_the_rules_and_they_run_whole_episodes():
    env = mrpp_env.parallel_env(n_robots=4, n_obstacles=8, expert_labels=False)
    for name in ("greedy", "greedy-safe"):
        policy = make_policy(name, config=env.config)
        assert isinstance(policy, GreedyPolicy) and policy.name == name
        metrics = mrpp_env.run_episode(env, policy, seed=3)
        assert 0.0 <= metrics.success_rate <= 1.0
    with pytest.raises(ValueError, match="config"):
        make_policy("greedy", heads=2)


def test_greedy_safe_collides_less_than_greedy():
    """Over a few complex worlds the lidar check removes most collisions."""
    env = mrpp_env.parallel_env(map_type="complex", n_robots=6, n_obstacles=30)
    totals = {}
    for name in ("greedy", "greedy-safe"):
        policy = make_policy(name, config=env.config)
        totals[name] = sum(
            mrpp_env.run_episode(env, policy, seed=s).record.collisions.sum() for s in range(3)
        )
    assert totals["greedy-safe"] < 0.5 * totals["greedy"]
