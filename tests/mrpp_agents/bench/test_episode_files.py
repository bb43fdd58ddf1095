"""Episode files (mrpp_agents.bench.paired.save_episodes / load_episodes) keep every
field a summary reads, the revisit counts included."""

from __future__ import annotations

import numpy as np

from mrpp_agents.bench.paired import load_episodes, save_episodes
from mrpp_env.metrics import EpisodeRecord, summarize


def _record(k: int, revisits: bool) -> EpisodeRecord:
    return EpisodeRecord(
        reached=np.array([True, k % 2 == 0]),
        path_length=np.array([3.0, 4.5 + k]),
        expert_length=np.array([2.5, 4.0]),
        collisions=np.array([0, k]),
        reach_step=np.array([7, 9 if k % 2 == 0 else -1]),
        steps=12,
        max_cycles=20,
        policy_seconds=0.25,
        decisions=20,
        revisits=np.array([1, k + 2]) if revisits else None,
        robot_steps=np.array([7, 12]) if revisits else None,
    )


def test_round_trip_keeps_the_summary_revisits_included(tmp_path) -> None:
    records = [_record(k, revisits=True) for k in range(3)]
    save_episodes(tmp_path / "e.npz", records)
    back = load_episodes(tmp_path / "e.npz")
    assert summarize(back) == summarize(records)
    assert np.isfinite(summarize(back)["revisit_rate"]["value"])
    np.testing.assert_array_equal(back[2].revisits, [1, 4])


def test_records_without_revisit_counts_load_without_them(tmp_path) -> None:
    records = [_record(k, revisits=False) for k in range(2)]
    save_episodes(tmp_path / "e.npz", records)
    back = load_episodes(tmp_path / "e.npz")
    assert back[0].revisits is None and back[0].robot_steps is None
    assert np.isnan(summarize(back)["revisit_rate"]["value"])
