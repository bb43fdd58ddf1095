"""The communication comparison (:mod:`mrpp_agents.bench.communication`): the recipe is
enforced, runs resume and are not retrained, every arm scores the same test robots and
the same closed-loop worlds, and the decision rule reads the right intervals."""

from __future__ import annotations

import dataclasses
import json

import pytest

pytest.importorskip("torch")

from checkpoint_support import tiny_dataset  # noqa: E402

from mrpp_agents.bench import communication as comm  # noqa: E402
from mrpp_agents.bench.episodes import episodes_cache_file  # noqa: E402
from mrpp_env.datasets import DatasetReader  # noqa: E402

TINY = comm.CommunicationConfig(
    seeds=(0, 1),
    epochs=1,
    iterations=2,
    batch_size=8,
    encoder_channels=(4, 8, 8),
    hops=1,
    eval_maps=2,
    samples=50,
)


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    root = tmp_path_factory.mktemp("comm")
    data = tiny_dataset(root / "data")
    runs = root / "runs"
    done = comm.train_runs(TINY, data, runs, progress=False, threads=1)
    return data, runs, done


def test_every_arm_and_seed_is_trained_with_the_recipe(sweep):
    data, runs, done = sweep
    assert [p.name for p in done] == [f"{a}-s{s}" for s in (0, 1) for a in comm.ARMS]
    stamps = {p: (p / "best.pt").stat().st_mtime_ns for p in done}
    again = comm.train_runs(TINY, data, runs, progress=False, threads=1)  # nothing to do
    assert {p: (p / "best.pt").stat().st_mtime_ns for p in again} == stamps
    shuffled = json.loads((runs / "geognn-shuffled-s1" / "config.json").read_text())
    assert shuffled["training"]["neighbours"] == "shuffled"
    assert shuffled["model"]["encoder_channels"] == [4, 8, 8]


def test_a_run_of_another_recipe_or_data_set_is_refused(sweep, tmp_path):
    data, runs, _ = sweep
    with pytest.raises(ValueError, match=r"training\.lr is 0\.001, the recipe's 0\.002"):
        comm.check_run(runs / "cnn-s0", dataclasses.replace(TINY, lr=2e-3), "cnn", 0, data)
    with pytest.raises(ValueError, match="encoder_channels"):
        comm.check_run(
            runs / "geognn-s0",
            dataclasses.replace(TINY, encoder_channels=(8, 8, 8)),
            "geognn",
            0,
            data,
        )
    with pytest.raises(ValueError, match="training.seed"):
        comm.check_run(runs / "cnn-s1", TINY, "cnn", 0, data)
    other = tiny_dataset(tmp_path / "other")
    (other / "manifest.json").write_text((other / "manifest.json").read_text() + " ")
    with pytest.raises(ValueError, match="another data set"):
        comm.check_run(runs / "cnn-s0", TINY, "cnn", 0, other)


def test_compare_pairs_every_arm_on_the_same_robots_and_worlds(sweep):
    data, runs, _ = sweep
    result = comm.compare(TINY, data, runs, closed_loop=True)
    assert result["seeds"] == {arm: 2 for arm in comm.ARMS}
    assert set(result["open_loop"]) == {label for label, *_ in comm.COMPARISONS}
    by_run = {(r["arm"], r["seed"]): r for r in result["runs"]}
    for (arm, seed), row in by_run.items():
        if comm.ARMS[arm].neighbours == "own":  # the BC test pass is the same network
            stored = json.loads((runs / f"{arm}-s{seed}" / "test_metrics.json").read_text())
            assert row["test_accuracy"] == pytest.approx(stored["test_accuracy"], abs=1e-12)
    # the difference is the mean over seeds of the candidate minus the baseline's
    for label, base, cand in comm.COMPARISONS[:2]:
        mean = {
            a: sum(r["test_accuracy"] for r in result["runs"] if r["arm"] == a) / 2
            for a in (base, cand)
        }
        d = result["open_loop"][label]["accuracy"]
        assert d["value"] == pytest.approx(mean[cand] - mean[base], abs=1e-12)
        assert d["ci_low"] <= d["value"] <= d["ci_high"]
    assert result["decision"]["verdict"] == "undecided"  # 2 < MIN_SEEDS seeds
    closed = result["closed_loop"]
    assert closed["seeds"] == {"cnn": 2, "geognn": 2} and closed["maps"] == 2
    cache = episodes_cache_file(DatasetReader(data).config, TINY.eval_maps, TINY.eval_seed)
    assert (runs / "geognn-s1" / cache).exists()
    assert not (runs / "geognn-shuffled-s0" / cache).exists()  # open loop only
    again = comm.compare(TINY, data, runs)["closed_loop"]  # from the caches (NaN-aware)
    assert json.dumps(again, sort_keys=True) == json.dumps(closed, sort_keys=True)


def _interval(low: float, high: float) -> dict:
    return {"accuracy": {"value": (low + high) / 2, "ci_low": low, "ci_high": high}}


@pytest.mark.parametrize(
    ("vs_cnn", "vs_shuffled", "seeds", "verdict"),
    [
        ((0.01, 0.03), (0.002, 0.02), 3, "helps"),
        ((0.01, 0.03), (-0.01, 0.02), 3, "not shown"),  # capacity, not the neighbours
        ((-0.02, 0.01), (0.01, 0.02), 3, "not shown"),
        ((0.01, 0.03), (0.002, 0.02), 2, "undecided"),
    ],
)
def test_the_decision_rule(vs_cnn, vs_shuffled, seeds, verdict):
    open_loop = {
        "geognn - cnn": _interval(*vs_cnn),
        "geognn - geognn-shuffled": _interval(*vs_shuffled),
    }
    decision = comm.decide(open_loop, {arm: seeds for arm in comm.ARMS})
    assert decision["verdict"] == verdict
    if verdict == "not shown":
        failing = [k for k, ok in decision["above_zero"].items() if not ok]
        assert len(failing) == 1 and failing[0] in decision["reason"]


def test_bad_configs_name_the_field():
    with pytest.raises(ValueError, match="CommunicationConfig.epochs"):
        comm.CommunicationConfig(epochs=0)
    with pytest.raises(ValueError, match="CommunicationConfig.seeds"):
        comm.CommunicationConfig(seeds=(1, 1))
    with pytest.raises(ValueError, match="arm must be one of"):
        TINY.arm("magat")
    with pytest.raises(ValueError, match="shard"):
        comm.train_runs(TINY, ".", ".", shard=(2, 2))
