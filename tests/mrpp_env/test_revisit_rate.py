"""The revisit rate beside SR (:mod:`mrpp_env.metrics`): RewardConfig's *revisited*
measure counted per robot on a hand-built trajectory, pooled over robots and maps, and
recorded by :func:`mrpp_env.run_episode`."""

from __future__ import annotations

import numpy as np

import mrpp_env
from mrpp_env.metrics import EpisodeRecord, count_revisits, revisit_rate, summarize


def _record(revisits, robot_steps) -> EpisodeRecord:
    n = len(revisits)
    return EpisodeRecord(
        reached=np.zeros(n, dtype=bool),
        path_length=np.ones(n),
        expert_length=np.ones(n),
        collisions=np.zeros(n, dtype=np.int64),
        reach_step=np.full(n, -1),
        steps=10,
        max_cycles=10,
        revisits=np.asarray(revisits),
        robot_steps=np.asarray(robot_steps),
    )


def test_count_revisits_on_a_hand_built_trajectory() -> None:
    step = 0.5
    east, west = np.array([0.5, 0.0]), np.array([-0.5, 0.0])
    p = [np.zeros(2)]
    for move in (east, east, west, east, west, np.zeros(2), west):
        p.append(p[-1] + move)
    # x: 0, .5, 1, .5, 1, .5, .5 (stopped), 0
    # step 3 (back to 0.5, where it was 2 steps before): revisit; step 4 (1.0): revisit;
    # step 5 (0.5): revisit; step 6 stopped: never a revisit; step 7 (0.0, 7 steps
    # before): revisit within the window of 8, not within a window of 4
    assert count_revisits(p, step, 8) == 4
    assert count_revisits(p, step, 4) == 3
    assert count_revisits(p[:3], step, 8) == 0  # straight ahead


def test_revisit_rate_is_a_mean_over_robots_per_map_and_pooled() -> None:
    one = _record([4, 0], [8, 8])
    np.testing.assert_array_equal(one.revisit_rate, [0.5, 0.0])
    two = _record([1, 3], [2, 0])  # a robot that never stepped is left out
    assert revisit_rate([one]) == 0.25
    assert revisit_rate([one, two]) == (0.5 + 0.0 + 0.5) / 3
    old = EpisodeRecord(**{**one.__dict__, "revisits": None, "robot_steps": None})
    assert np.isnan(revisit_rate([old]))  # records without counts
    assert summarize([one], samples=20)["revisit_rate"]["value"] == 0.25


def test_run_episode_records_revisits() -> None:
    env = mrpp_env.parallel_env(n_robots=2, n_obstacles=4, max_cycles=12)
    # east, west, east, ... : every step from the second on moves back onto a position
    metrics = mrpp_env.run_episode(
        env, lambda obs, infos: {a: 0 if env.num_steps % 2 == 0 else 4 for a in obs}, seed=1
    )
    record = metrics.record
    assert record.robot_steps.tolist() == [12, 12] or record.reached.any()
    moved = record.robot_steps > 1
    assert (record.revisits[moved] >= 1).all()
    assert metrics.revisit_rate == revisit_rate([record])
