"""The DAgger budget protocol (mrpp_agents.bench.dagger_budget): the stopping rule, a run
extended round by round equals one planned up front, and the paired test."""

from __future__ import annotations

import json

import pytest

torch = pytest.importorskip("torch")

import mrpp_env  # noqa: E402
from mrpp_agents.bc.config import TrainConfig  # noqa: E402
from mrpp_agents.bc.train import train  # noqa: E402
from mrpp_agents.bench.dagger_budget import (  # noqa: E402
    DaggerBudget,
    compare,
    episodes_file,
    extend_run,
    read_rounds,
    step_control,
    stop_reason,
)
from mrpp_agents.dagger import dagger  # noqa: E402
from mrpp_env.datasets import generate_dataset  # noqa: E402

ENV = mrpp_env.EnvConfig(n_robots=4, n_obstacles=8, max_cycles=12)


def _row(k: int, aggregate: int, best: bool) -> dict[str, str]:
    return {"round": str(k), "aggregate_snapshots": str(aggregate), "best": str(best)}


def test_stop_reason_needs_the_aggregate_and_patience() -> None:
    budget = DaggerBudget(min_aggregate=100, patience=2, max_rounds=6)
    assert stop_reason([], budget) is None
    rising = [_row(0, 40, True), _row(1, 70, True), _row(2, 110, True)]
    assert stop_reason(rising, budget) is None  # still rising
    flat = [*rising, _row(3, 140, False)]
    assert stop_reason(flat, budget) is None  # one round without a better score
    flat.append(_row(4, 170, False))
    assert "best round 2" in stop_reason(flat, budget)
    small = [_row(0, 10, True), _row(1, 20, False), _row(2, 30, False), _row(3, 40, False)]
    assert stop_reason(small, budget) is None  # flat but the aggregate is too small
    long = [_row(k, 10 * k, k == 0) for k in range(7)]
    assert "max_rounds=6" in stop_reason(long, budget)


def test_bad_budget_names_the_field() -> None:
    with pytest.raises(ValueError, match="DaggerBudget.patience"):
        DaggerBudget(patience=0)
    with pytest.raises(ValueError, match="val_seed must differ from test_seed"):
        DaggerBudget(val_seed=0, test_seed=0)
    with pytest.raises(ValueError, match="DaggerBudget.augment"):
        DaggerBudget(augment="d8")


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("dagger_budget")
    generate_dataset(
        "simple-grid", 40, root / "data", base_config=ENV, snapshots_per_shard=8, progress=False
    )
    config = TrainConfig(epochs=1, iterations=3, batch_size=4, seed=0)
    train("cnn", root / "data", root / "bc", hops=2, config=config, progress=False)
    return root / "data", root / "bc"


TINY = DaggerBudget(
    episodes_per_round=2,
    steps_per_round=2,
    batch_size=4,
    val_maps=2,
    min_aggregate=1,
    patience=1,
    max_rounds=3,
    test_maps=3,
    samples=50,
)


def test_extended_run_equals_one_planned_up_front_and_pairs_with_bc(setup, tmp_path) -> None:
    data, bc = setup
    rows, reason = extend_run(bc, data, tmp_path / "grown", TINY, seed=0, progress=False)
    assert reason == stop_reason(rows, TINY) and reason is not None
    rounds = int(rows[-1]["round"])
    assert 1 <= rounds <= TINY.max_rounds
    planned = TINY.dagger_config(rounds, seed=0)
    dagger(bc, data, tmp_path / "planned", planned, progress=False)

    def strip(rs):
        return [{k: v for k, v in r.items() if k != "seconds"} for r in rs]

    assert strip(read_rounds(tmp_path / "grown")) == strip(read_rounds(tmp_path / "planned"))
    # a rerun finds the run finished and trains nothing
    again, reason_again = extend_run(bc, data, tmp_path / "grown", TINY, seed=0, progress=False)
    assert again == rows and reason_again == reason
    stored = json.loads((tmp_path / "grown" / "config.json").read_text())["training"]
    assert stored["dagger"]["augment"] == "d4" and stored["dagger"]["val_maps"] == 2

    result = compare([bc], [tmp_path / "grown"], {"simple": ENV}, TINY)
    test = result["tests"]["simple"]
    assert test["seeds"] == {"bc": 1, "dagger": 1} and test["maps"] == 3
    diff = test["dagger - bc"]["success_rate"]
    assert diff["ci_low"] <= diff["value"] <= diff["ci_high"]
    assert (bc / episodes_file(ENV, TINY)).is_file()
    assert (tmp_path / "grown" / episodes_file(ENV, TINY)).is_file()
    assert result["dagger"][0]["stop"] == reason
    # the anatomy per side and seed agrees with the paired difference (one seed, equal teams)
    before, after = test["anatomy"]["bc"][0], test["anatomy"]["dagger"][0]
    assert after["success_rate"] - before["success_rate"] == pytest.approx(diff["value"])
    assert before["robots"] == after["robots"] == 3 * ENV.n_robots


def test_step_control_runs_the_dagger_runs_rounds_on_the_expert_data(setup, tmp_path) -> None:
    data, bc = setup
    with pytest.raises(ValueError, match="has not stopped"):
        step_control(TINY, tmp_path / "nothing")
    rows, _ = extend_run(bc, data, tmp_path / "dagger", TINY, seed=0, progress=False)
    control = step_control(TINY, tmp_path / "dagger")
    assert control.episodes_per_round == 0 and control.max_rounds == int(rows[-1]["round"])
    got, reason = extend_run(bc, data, tmp_path / "control", control, seed=0, progress=False)
    assert [r["round"] for r in got] == [r["round"] for r in rows]
    assert "max_rounds" in reason
    assert {r["aggregate_snapshots"] for r in got} == {rows[0]["aggregate_snapshots"]}
    # round 0 is the same BC network on the same validation worlds
    assert got[0]["val_success_rate"] == rows[0]["val_success_rate"]
