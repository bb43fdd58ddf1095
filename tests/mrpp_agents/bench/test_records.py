"""Typed bench records, presets and results: keys, JSON round trips, the legacy format."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest

pytest.importorskip("torch")

from mrpp_agents.bench import PRESETS, BenchResults, Preset, convert_results, plan  # noqa: E402
from mrpp_agents.bench.records import (  # noqa: E402
    RECORD_KINDS,
    CompareRecord,
    DaggerRecord,
    DataRecord,
    DiagnosticsRecord,
    EncoderRecord,
    Estimate,
    FinetuneRecord,
    GapRecord,
    HeadRecord,
    RecordError,
    RolloutRecord,
    RuleRecord,
    SpeedRecord,
    Summary,
    TrainRecord,
    read_record,
    record_from_json,
)
from mrpp_agents.bench.speed.report import Figure, Target  # noqa: E402
from mrpp_agents.policies.pretrained import PRETRAINED  # noqa: E402
from mrpp_env import EnvConfig  # noqa: E402

QUICK = Path(__file__).resolve().parent / "data" / "legacy_quick_results.json"
"""A quick-preset results.json written before records were typed (and before the rule,
comparison and edge-drop cells existed): the legacy format must keep reading."""
LEGACY_ONLY_KINDS = ("rule", "compare", "dagger")


def _examples() -> list:
    summary = Summary((("success_rate", Estimate(0.9, 0.85, 0.95)),
                       ("flowtime_increase_success", Estimate(float("nan")))))  # fmt: skip
    return [
        DataRecord(dataset="simple-random").finished(snapshots=40, bytes_per_snapshot=8000.5),
        TrainRecord(table="table1", dataset="simple-grid", model="cnn", hops=2, seed=1).finished(
            test_accuracy=0.7, val_accuracy=0.71, parameters=10, run_dir="runs/x"
        ),
        TrainRecord(
            table="table3",
            dataset="simple-random",
            model="geognn",
            hops=2,
            seed=0,
            variant="fourier",
        ).failure("RuntimeError: boom", ("Traceback", "RuntimeError: boom")),  # fmt: skip
        RolloutRecord(table="table2", map_type="simple", model="expert").finished(
            summary=summary, maps=2, run_dir="expert"
        ),
        RolloutRecord(
            table="table3",
            map_type="complex",
            model="geognn",
            hops=1,
            dataset="complex-random",
            variant="none",
        ),  # fmt: skip
        RuleRecord(dataset="simple-random", rule="greedy-safe").finished(
            test_accuracy=0.77, val_accuracy=0.76, test=summary, run_dir="runs/r"
        ),
        CompareRecord(
            table="table1", where="simple-random", candidate="geognn-h2", baseline="cnn-h2"
        ).finished(diff=summary, seeds=(0, 1)),
        EncoderRecord(table="table1", dataset="walls-grid").finished(
            test_accuracy=0.8,
            val_accuracy=0.79,
            parameters=5,
            run_dir="runs/e",
            cache_dir="cache/walls-grid",
            test=summary,
        ),  # fmt: skip
        HeadRecord(
            table="table1", dataset="walls-grid", model="geognn", hops=2, seed=2, variant="fourier"
        ),  # fmt: skip
        DaggerRecord(map_type="walls", model="cnn", hops=2, dataset="walls-grid").finished(
            run_dir="runs/d",
            init_run="runs/i",
            best_round=1,
            init_val_success_rate=0.5,
            best_val_success_rate=0.6,
        ),
        SpeedRecord(name="data").finished(
            figures=(Figure("gen", "snapshots/s", 50.0, Target(">=", 100.0)),),
            details=json.dumps({"a": [1, 2]}),
            notes=("n",),
            log_tail=("line 1", "line 2"),
        ),
        FinetuneRecord(seed=2).finished(
            run_dir="runs/finetune/s2",
            timesteps=12288,
            best_timesteps=0,
            best_val_success_rate=0.88,
            best=json.dumps({"success_rate": 0.88, "timesteps": 0}, sort_keys=True),
        ),
        RolloutRecord(table="finetune", map_type="complex", model="finetuned", seed=2).finished(
            summary=summary, maps=2, run_dir="runs/finetune/s2"
        ),
        RolloutRecord(
            table="table2",
            map_type="complex",
            model="cnn",
            hops=2,
            dataset="complex-random",
            dagger=True,
            last=True,
            safety=False,
        ),  # fmt: skip
        CompareRecord(
            table="finetune", where="complex", candidate="finetuned", baseline="bc"
        ).finished(diff=summary, seeds=(0, 1, 2), maps=2),
        GapRecord(map_type="complex", model="cnn", hops=2, last=True, safety=False).finished(
            maps=2,
            gap_closed=float("nan"),
            gap_ci_low=float("nan"),
            gap_ci_high=0.5,
            expert=summary,
        ),  # fmt: skip
        DiagnosticsRecord(map_type="complex", model="geognn", hops=2).finished(
            run_dir="runs/dagger/complex/geognn/h2",
            details=json.dumps({"rounds": [{"round": "0"}], "on_policy": {}, "fit": {}}),
        ),
    ]


def test_keys_are_the_harness_layout() -> None:
    keys = [r.key for r in _examples()]
    assert keys == [
        "data/simple-random",
        "table1/simple-grid/cnn/h2/s1",
        "table3/simple-random/geognn-fourier/h2/s0",
        "table2/simple/expert",
        "table3/complex/geognn-none/h1",
        "table1/simple-random/greedy-safe",
        "compare/table1/simple-random/geognn-h2--vs--cnn-h2",
        "encoder/walls-grid",
        "table1/walls-grid/geognn-fourier/h2/s2",
        "dagger/walls/cnn/h2",
        "speed/data",
        "finetune/s2",
        "finetune/complex/finetuned/s2",
        "table2/complex/cnn/h2/dagger-last/safety-off",
        "compare/finetune/complex/finetuned--vs--bc",
        "gap/complex/cnn/h2/last/safety-off",
        "diagnostics/complex/geognn/h2",
    ]
    # the shipped checkpoints name their harness cells through the record class
    assert PRETRAINED["geognn-pretrained"] == "table1/simple-random/geognn/h2/s0"
    assert PRETRAINED["cnn-pretrained"] == "table1/simple-random/cnn/h2/s0"


def test_round_trip_of_every_kind(tmp_path) -> None:
    examples = _examples()
    assert {type(r).kind for r in examples} == set(RECORD_KINDS)
    for record in examples:
        data = json.loads(json.dumps(record.to_json()))  # through real JSON text
        back = record_from_json(data)
        assert type(back) is type(record) and back.key == record.key
        assert json.dumps(back.to_json(), sort_keys=True) == json.dumps(
            record.to_json(), sort_keys=True
        )
        path = tmp_path / "r.json"
        path.write_text(json.dumps(record.to_json()))
        assert read_record(path).key == record.key
    speed = next(r for r in examples if isinstance(r, SpeedRecord))
    assert speed.to_json()["target_met"] is False and speed.ok
    assert speed.to_json()["details"] == {"a": [1, 2]}
    assert math.isnan(
        record_from_json(examples[3].to_json()).metric("flowtime_increase_success").value
    )


def test_records_are_immutable() -> None:
    """Frozen, and no field holds a dict or a list (immutable all the way down)."""

    def mutable(value) -> bool:
        if isinstance(value, dict | list | set):
            return True
        if isinstance(value, tuple):
            return any(mutable(v) for v in value)
        if dataclasses.is_dataclass(value):
            return any(mutable(getattr(value, f.name)) for f in dataclasses.fields(value))
        return False

    for record in _examples():
        with pytest.raises(dataclasses.FrozenInstanceError):
            record.status = "ok"  # type: ignore[misc]
        assert not mutable(record), record
    for preset in PRESETS.values():
        assert not mutable(preset), preset.name
        for stage in plan(preset):
            assert not any(mutable(c) for c in stage)


def test_bad_records_name_the_problem() -> None:
    with pytest.raises(ValueError, match=r"TrainRecord\.status must be one of"):
        TrainRecord(table="table1", dataset="d", model="cnn", hops=1, seed=0, status="done")
    with pytest.raises(ValueError, match=r"TrainRecord\.table must be one of"):
        TrainRecord(table="table2", dataset="d", model="cnn", hops=1, seed=0)
    good = _examples()[1].to_json()
    with pytest.raises(RecordError, match="does not match its fields"):
        record_from_json({**good, "key": "table1/simple-grid/cnn/h3/s1"})
    with pytest.raises(RecordError, match=r"unknown field\(s\) \['colour'\]"):
        record_from_json({**good, "colour": "red"})
    with pytest.raises(RecordError, match="kind must be one of"):
        record_from_json({**good, "kind": "bogus"})
    with pytest.raises(RecordError, match="unknown table"):
        record_from_json({"key": "x", "table": "table9"})


def test_legacy_results_json_is_read() -> None:
    """results/quick/results.json (written before records were typed) reads completely:
    same keys as the quick preset's plan, the same numbers."""
    raw = json.loads(QUICK.read_text())
    results = BenchResults.from_json(raw)
    assert results.unreadable == ()
    assert results.preset == PRESETS["quick"]
    planned = [c for s in plan(PRESETS["quick"]) for c in s]
    read = [r.key for r in results.records]
    assert {c["key"] for c in raw["cells"]} <= set(read)
    assert read == [c.key for c in planned if c.key in set(read)]
    new = [c for c in planned if c.key not in set(read)]
    # what the old folder lacks are the cells added since: rules, comparisons, the rule
    # baselines and edge-drop runs in closed loop (a resume runs just those)
    assert new and all(
        type(c).kind in LEGACY_ONLY_KINDS
        or getattr(c, "model", None) in ("greedy", "greedy-safe")
        or getattr(c, "drop_edges", False)
        or getattr(c, "dagger", False)
        for c in new
    ), [c.key for c in new if type(c).kind not in LEGACY_ONLY_KINDS][:5]
    by_key = {r.key: r for r in results.records}
    old = raw["cells"][0]
    assert by_key[old["key"]].test_accuracy == old["test_accuracy"]
    expert = next(c for c in raw["cells"] if c["key"] == "table2/simple/expert")
    assert (
        by_key["table2/simple/expert"].metric("makespan").ci_high
        == (expert["summary"]["makespan"]["ci_high"])
    )
    speed = by_key["speed/env"]
    assert isinstance(speed, SpeedRecord) and speed.target_met is True
    assert json.loads(speed.details)["mrpp"]["30"]["lidar"]["calls"] == 2000
    assert isinstance(by_key["data/simple-grid"], DataRecord)


def test_convert_results_keeps_every_number(tmp_path) -> None:
    out = convert_results(QUICK, tmp_path / "results.json")
    new = json.loads(out.read_text())
    assert new["format"] == 2 and len(new["cells"]) == 47
    again = BenchResults.load(out)
    old = BenchResults.load(QUICK)
    assert [r.to_json() for r in again.records] == [r.to_json() for r in old.records]


def test_preset_holds_configs_and_round_trips() -> None:
    smoke = PRESETS["smoke"]
    assert smoke.env == EnvConfig(n_robots=5, n_obstacles=10)
    assert (smoke.train.epochs, smoke.train.iterations, smoke.train.batch_size) == (1, 2, 4)
    assert smoke.speed_args_of("data") == ("--snapshots", "100")
    assert smoke.speed_args_of("nope") == ()
    for preset in PRESETS.values():
        assert Preset.from_json(json.loads(json.dumps(preset.to_json()))) == preset
    legacy = json.loads(QUICK.read_text())["preset_config"]
    assert "n_robots" in legacy and "env" not in legacy  # the old flat format
    assert Preset.from_json(legacy) == PRESETS["quick"]


def test_preset_validation() -> None:
    base = dataclasses.asdict(PRESETS["smoke"]) | {"env": PRESETS["smoke"].env,
                                                     "train": PRESETS["smoke"].train}  # fmt: skip
    with pytest.raises(ValueError, match=r"Preset\.models must be one of"):
        Preset(**{**base, "models": ("cnn", "resnet")})
    with pytest.raises(ValueError, match=r"Preset\.snapshots must be an integer >= 1, got 0"):
        Preset(**{**base, "snapshots": 0})
    with pytest.raises(ValueError, match=r"Preset\.speed_args"):
        Preset(**{**base, "speed_args": (("gpu", ("--x",)),)})
    with pytest.raises(ValueError, match=r"Preset\.ablation_dataset must be one of"):
        Preset(**{**base, "ablation_dataset": "complex-grid"})
