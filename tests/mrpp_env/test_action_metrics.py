"""Tests of :mod:`mrpp_env.action_metrics` and :mod:`mrpp_agents.evaluation.offline`: exact and
tie-aware accuracy, regret, intervals over worlds, paired differences."""

from __future__ import annotations

import numpy as np
import pytest

from mrpp_env.action_metrics import (
    TIE_TOLERANCE,
    Predictions,
    bootstrap,
    paired_difference,
)

INF = np.inf


def costs_row(best: int, values: dict[int, float], stop: float = 5.5) -> np.ndarray:
    row = np.full(9, 6.0)
    row[8] = stop
    for a, v in values.items():
        row[a] = v
    row[best] = 5.0
    return row


def test_exact_tie_aware_and_regret_by_hand():
    costs = np.stack(
        [
            costs_row(0, {1: 5.0 + TIE_TOLERANCE / 2}),  # runner-up within 2 cm
            costs_row(2, {3: 5.3}),
            costs_row(4, {5: INF}),  # a colliding move: effective cost = stop's
            costs_row(6, {}),
        ]
    )
    labels = np.array([0, 2, 4, 6])
    p = Predictions(np.array([1, 3, 5, 6]), labels, costs, np.array([0, 0, 1, 1]))
    per = p.per_robot()
    np.testing.assert_array_equal(per["accuracy"], [0, 0, 0, 1])
    np.testing.assert_array_equal(per["accuracy_2cm"], [1, 0, 0, 1])
    np.testing.assert_allclose(per["regret_m"], [TIE_TOLERANCE / 2, 0.3, 0.5, 0.0])
    summary = bootstrap(p, samples=200)
    assert summary["accuracy"]["value"] == pytest.approx(0.25)
    assert summary["accuracy_2cm"]["value"] == pytest.approx(0.5)
    assert summary["regret_m"]["value"] == pytest.approx((0.01 + 0.3 + 0.5) / 4)
    for m in summary.values():
        assert m["ci_low"] <= m["value"] <= m["ci_high"]


def test_regret_is_clipped_at_zero_in_a_local_minimum():
    costs = costs_row(0, {}, stop=4.0)[None]  # stop cheaper than every move
    p = Predictions(np.array([8]), np.array([0]), costs, np.array([0]))
    assert p.per_robot()["regret_m"][0] == 0.0


def test_intervals_resample_worlds_not_robots():
    """100 robots of one world are one unit: the interval of one world is a point."""
    rng = np.random.default_rng(0)
    labels = rng.integers(0, 8, 100)
    costs = np.stack([costs_row(int(b), {}) for b in labels])
    actions = np.where(rng.random(100) < 0.6, labels, (labels + 1) % 8)
    one_world = bootstrap(Predictions(actions, labels, costs, np.zeros(100, int)))
    assert one_world["accuracy"]["ci_low"] == one_world["accuracy"]["ci_high"]
    many = bootstrap(Predictions(actions, labels, costs, np.arange(100) // 4))
    assert many["accuracy"]["ci_low"] < many["accuracy"]["value"] < many["accuracy"]["ci_high"]


def test_paired_difference():
    rng = np.random.default_rng(1)
    labels = rng.integers(0, 8, 400)
    costs = np.stack([costs_row(int(b), {}) for b in labels])
    worlds = np.arange(400) // 8
    base = Predictions(np.where(rng.random(400) < 0.5, labels, 8), labels, costs, worlds)
    same = paired_difference(base, base)
    assert all(v == {"value": 0.0, "ci_low": 0.0, "ci_high": 0.0} for v in same.values())
    better = base.with_actions(labels)  # perfect
    diff = paired_difference(base, better)
    gain = diff["accuracy"]
    assert gain["value"] == pytest.approx(1.0 - base.per_robot()["accuracy"].mean())
    assert 0 < gain["ci_low"] <= gain["value"] <= gain["ci_high"]
    assert diff["regret_m"]["ci_high"] < 0
    other = Predictions(base.actions, base.labels, base.costs, worlds + 1)
    with pytest.raises(ValueError, match="same robots"):
        paired_difference(base, other)
    with pytest.raises(ValueError, match="costs must have shape"):
        Predictions(base.actions, base.labels, base.costs[:, :8], worlds)


def calibrate_batchnorm(net, data) -> None:
    """Running BatchNorm statistics = those of the training split (at init they are the
    identity, which leaves every logit at the mapper's bias: one action for all)."""
    import torch

    from mrpp_agents.data.loading import make_loader

    for m in net.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.reset_running_stats()
            m.momentum = None  # cumulative average over the pass
    net.train()
    with torch.no_grad():
        for batch in make_loader(data, "train", batch_size=64, shuffle=False):
            net(batch.local_map, batch.edge_index, batch.edge_attr)
    net.eval()


def test_offline_predictions_line_up(tmp_path):
    torch = pytest.importorskip("torch")
    from mrpp_agents import make_policy
    from mrpp_agents.evaluation.offline import network_predictions, policy_predictions
    from mrpp_agents.nn import PolicyNet
    from mrpp_env import EnvConfig
    from mrpp_env.datasets import DatasetReader, generate_dataset

    base = EnvConfig(n_robots=5, n_obstacles=8)
    generate_dataset("simple-grid", 60, tmp_path, base_config=base, progress=False)
    greedy = policy_predictions(make_policy("greedy", config=base), tmp_path, "test")
    torch.manual_seed(0)
    net = PolicyNet("geognn", hops=2)
    calibrate_batchnorm(net, tmp_path)
    linked = network_predictions(net, tmp_path, "test")
    alone = network_predictions(net, tmp_path, "test", drop_edges=True)
    for p in (linked, alone):
        np.testing.assert_array_equal(p.labels, greedy.labels)
        np.testing.assert_array_equal(p.worlds, greedy.worlds)
    assert len(greedy.labels) == DatasetReader(tmp_path).split_size("test") * 5 > 0
    assert (linked.actions != alone.actions).any()  # the fresh GeoGNN hears its neighbours
    cnn = PolicyNet("cnn")
    np.testing.assert_array_equal(
        network_predictions(cnn, tmp_path, "test").actions,
        network_predictions(cnn, tmp_path, "test", drop_edges=True).actions,
    )
    # greedy agrees with the expert far more often than chance
    assert greedy.per_robot()["accuracy"].mean() > 0.3
