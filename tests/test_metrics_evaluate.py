"""Metric functions on hand-computed examples; closed-loop evaluation end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mrpp_env.metrics import (
    EpisodeRecord,
    all_success_rate,
    bootstrap_ci,
    collisions_per_robot,
    decision_latency_ms,
    flowtime_increase,
    makespan,
    paired_bootstrap_ci,
    success_rate,
    summarize,
)


def _record(reached, path, expert, collisions, steps, max_cycles=100, seconds=0.0, decisions=0):
    reached = np.asarray(reached, dtype=bool)
    reach_step = np.where(reached, np.arange(1, len(reached) + 1) * 10, -1)
    return EpisodeRecord(
        reached=reached,
        path_length=np.asarray(path, dtype=float),
        expert_length=np.asarray(expert, dtype=float),
        collisions=np.asarray(collisions),
        reach_step=reach_step,
        steps=steps,
        max_cycles=max_cycles,
        policy_seconds=seconds,
        decisions=decisions,
    )


A = _record(
    [1, 1, 0], [12.0, 10.0, 3.0], [10.0, 10.0, 6.0], [1, 0, 2], 100, seconds=1.0, decisions=250
)
B = _record([1, 1], [5.0, 8.0], [5.0, 4.0], [0, 0], 20, seconds=0.5, decisions=30)


def test_hand_computed_metrics() -> None:
    assert success_rate([A, B]) == pytest.approx(4 / 5)
    # successful robots: +20 %, 0 %, 0 %, +100 %  -> mean 30 %
    assert flowtime_increase([A, B], "success") == pytest.approx(0.30)
    # all robots also count A's failed robot at (3 - 6) / 6 = -50 %  -> mean 14 %
    assert flowtime_increase([A, B], "all") == pytest.approx((0.2 + 0 - 0.5 + 0 + 1.0) / 5)
    assert all_success_rate([A, B]) == pytest.approx(0.5)
    assert collisions_per_robot([A, B]) == pytest.approx(3 / 5)
    assert makespan([A, B]) == pytest.approx((100 + 20) / 2)  # A failed: max_cycles
    assert decision_latency_ms([A, B], "step") == pytest.approx(1e3 * 1.5 / 120)
    assert decision_latency_ms([A, B], "robot") == pytest.approx(1e3 * 1.5 / 280)
    with pytest.raises(ValueError, match="which"):
        flowtime_increase([A], "some")


def test_paired_bootstrap_cancels_shared_map_difficulty() -> None:
    # Ten maps of very different difficulty; the candidate reaches one more robot of
    # three on every map: the paired difference is exactly +1/3 on every resample.
    easy = [_record([1, 1, 0], [1, 1, 1], [1, 1, 1], [0, 0, 0], 50) for _ in range(5)]
    hard = [_record([0, 0, 0], [1, 1, 1], [1, 1, 1], [0, 0, 0], 100) for _ in range(5)]
    better_easy = [_record([1, 1, 1], [1, 1, 1], [1, 1, 1], [0, 0, 0], 50) for _ in range(5)]
    better_hard = [_record([1, 0, 0], [1, 1, 1], [1, 1, 1], [0, 0, 0], 100) for _ in range(5)]
    base, cand = easy + hard, better_easy + better_hard
    diff, lo, hi = paired_bootstrap_ci(base, cand, success_rate, samples=200)
    assert diff == pytest.approx(1 / 3)
    assert lo == pytest.approx(1 / 3) and hi == pytest.approx(1 / 3)
    # Unpaired intervals of the two are wide and overlap.
    assert (
        bootstrap_ci(cand, success_rate, samples=200)[0]
        < bootstrap_ci(base, success_rate, samples=200)[1]
    )
    # Swapping the roles flips the sign; unequal lengths are an error.
    assert paired_bootstrap_ci(cand, base, success_rate, samples=50)[0] == pytest.approx(-1 / 3)
    with pytest.raises(ValueError, match="equal length"):
        paired_bootstrap_ci(base, cand[:-1], success_rate)


def test_bootstrap_interval_brackets_and_is_seeded() -> None:
    records = [A, B] * 5
    lo, hi = bootstrap_ci(records, success_rate, seed=1)
    assert lo <= success_rate(records) <= hi
    assert (lo, hi) == bootstrap_ci(records, success_rate, seed=1)
    assert bootstrap_ci([A] * 4, success_rate) == pytest.approx((2 / 3, 2 / 3))
    summary = summarize(records, samples=200)
    assert set(summary) >= {"success_rate", "flowtime_increase_success", "all_success_rate"}


def test_expert_evaluation_and_paired_worlds(tmp_path) -> None:
    pytest.importorskip("torch")
    from mrpp_agents.evaluate import evaluate, evaluation_layouts
    from mrpp_env import EnvConfig

    result = evaluate("expert", map_type="complex", maps=4, seed=3, progress=False, out=tmp_path)
    s = result.summary
    assert s["success_rate"]["value"] >= 0.95
    assert 0.0 <= s["flowtime_increase_success"]["value"] < 0.1  # 8-direction moves only
    assert s["success_rate"]["ci_low"] <= s["success_rate"]["value"] <= s["success_rate"]["ci_high"]
    again = evaluate("expert", map_type="complex", maps=4, seed=3, workers=2, progress=False)
    assert again.summary["success_rate"] == s["success_rate"]
    assert [r.path_length.tolist() for r in again.records] == [
        r.path_length.tolist() for r in result.records
    ]
    data = json.loads((tmp_path / "evaluation.json").read_text())
    assert data["maps"] == 4 and len(data["per_map"]) == 4
    # identical worlds for every policy of the same seed; other seeds differ
    cfg = EnvConfig(map_type="complex")
    assert evaluation_layouts(cfg, 2, seed=3) == evaluation_layouts(cfg, 2, seed=3)
    assert evaluation_layouts(cfg, 1, seed=3) != evaluation_layouts(cfg, 1, seed=4)


def test_evaluate_cli_rejects_unknown_policy(capsys) -> None:
    pytest.importorskip("torch")
    from mrpp_env.cli import main

    assert main(["evaluate", "--policy", "no-such-run", "--maps", "1"]) == 2
    assert "must be 'expert', a run directory" in capsys.readouterr().err


def test_unknown_pretrained_name_is_a_clear_error() -> None:
    pytest.importorskip("torch")
    from mrpp_agents.pretrained import pretrained_path

    with pytest.raises(ValueError, match="unknown pretrained policy 'resnet'"):
        pretrained_path("resnet")


@pytest.mark.parametrize("name", ["cnn-pretrained", "geognn-pretrained"])
def test_shipped_pretrained_policies_load_and_act(name) -> None:
    pytest.importorskip("torch")
    import mrpp_env
    from mrpp_agents import load_policy
    from mrpp_agents.pretrained import pretrained_path

    metrics = json.loads((pretrained_path(name) / "test_metrics.json").read_text())
    assert metrics["test_accuracy"] > 0.5  # far above chance (1/8 directions)
    policy = load_policy(name)
    env = mrpp_env.parallel_env(expert_labels=False)
    obs, infos = env.reset(seed=0)
    actions = policy(obs, infos)
    assert set(actions) == set(env.agents) and all(0 <= a <= 8 for a in actions.values())
