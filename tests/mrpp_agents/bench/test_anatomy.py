"""The failure anatomy (mrpp_agents.bench.anatomy) and the shared test-episode cache name."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrpp_agents.bench.anatomy import failure_anatomy
from mrpp_agents.bench.episodes import episodes_cache_file
from mrpp_env import EnvConfig
from mrpp_env.metrics import EpisodeRecord


def _record(reached, path, expert) -> EpisodeRecord:
    n = len(reached)
    return EpisodeRecord(
        reached=np.array(reached),
        path_length=np.array(path, dtype=float),
        expert_length=np.array(expert, dtype=float),
        collisions=np.zeros(n, dtype=int),
        reach_step=np.where(reached, 10, -1),
        steps=100,
        max_cycles=100,
        revisits=np.array([0, 10, 0, 0]),
        robot_steps=np.array([20, 100, 100, 100]),
    )


def test_anatomy_sorts_failed_robots_by_path_covered() -> None:
    """Longest path 100 × 0.5 = 50 m: 45 m wandered, 5 m stalled, 20 m neither."""
    a = _record([True, False, False, False], [9.0, 45.0, 5.0, 20.0], [8.0, 14.0, 20.0, 30.0])
    b = _record([True, True, True, True], [9.0, 9.0, 9.0, 9.0], [8.0, 8.0, 8.0, 8.0])
    out = failure_anatomy([a, b], l_step=0.5)
    assert out["success_rate"] == pytest.approx(5 / 8)
    assert out["all_home"] == pytest.approx(0.5)
    assert out["failed"] == 3 and out["robots"] == 8
    assert out["wandered"] == pytest.approx(1 / 3) and out["stalled"] == pytest.approx(1 / 3)
    assert out["median_expert_m_failed"] == pytest.approx(20.0)
    assert out["median_expert_m_reached"] == pytest.approx(8.0)
    assert out["revisit_rate"] == pytest.approx(np.mean([0, 0.1, 0, 0, 0, 0.1, 0, 0]))


def test_anatomy_without_failures_is_nan_and_empty_is_refused() -> None:
    ok = _record([True] * 4, [9.0] * 4, [8.0] * 4)
    out = failure_anatomy([ok], l_step=0.5)
    assert out["failed"] == 0 and math.isnan(out["wandered"]) and math.isnan(out["stalled"])
    with pytest.raises(ValueError, match="records is empty"):
        failure_anatomy([], l_step=0.5)


def test_cache_names_differ_between_configs_of_one_map_type() -> None:
    base = EnvConfig(map_type="complex")
    other = EnvConfig(map_type="complex", n_obstacles=45)
    assert episodes_cache_file(base, 200, 0) != episodes_cache_file(other, 200, 0)
    assert episodes_cache_file(base, 200, 0) == episodes_cache_file(
        EnvConfig(map_type="complex"), 200, 0
    )
    assert episodes_cache_file(base, 200, 0) != episodes_cache_file(base, 200, 1)
