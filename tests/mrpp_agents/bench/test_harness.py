"""``mrpp bench``: smoke preset end to end, resume, failed cells, the Ray backend."""

from __future__ import annotations

import json
import os

import pytest

pytest.importorskip("torch")

from mrpp_agents.bench import (  # noqa: E402
    PRESETS,
    harness,  # noqa: E402
    plan,
    run_bench,
)
from mrpp_agents.bench.records import (  # noqa: E402
    RolloutRecord,
    SpeedRecord,
)

TABLES = ("table1", "table2", "table3")


def test_plan_covers_the_tables() -> None:
    stages = plan(PRESETS["quick"])
    keys = [c.key for s in stages for c in s]
    assert "table1/complex-random/geognn/h2/s0" in keys
    assert "table2/complex/geognn/h2" in keys and "table2/simple/expert" in keys
    assert "table3/simple-random/geognn-fourier/h2/s0" in keys
    assert "table3/simple/geognn-fourier/h2" in keys  # the variant in closed loop
    stage_of = {c.key: i for i, s in enumerate(stages) for c in s}
    assert (
        stage_of["table3/simple/geognn-none/h2"]
        > stage_of["table3/simple-random/geognn-none/h2/s0"]
    )
    assert len(keys) == len(set(keys))
    with pytest.raises(ValueError, match="--only"):
        plan(PRESETS["smoke"], ["table9"])


def test_smoke_end_to_end_resume_and_failures(tmp_path, monkeypatch) -> None:
    out = tmp_path / "bench"
    results = run_bench("smoke", only=TABLES, out=out, progress=False)
    cells = {c["key"]: c for c in results["cells"]}
    assert all(c["status"] == "ok" for c in cells.values()), cells
    assert 0 <= cells["table1/simple-random/geognn/h1/s0"]["test_accuracy"] <= 1
    expert = cells["table2/simple/expert"]["summary"]
    assert expert["success_rate"]["value"] >= 0.9
    fourier = cells["table3/simple/geognn-fourier/h1"]
    assert fourier["run_dir"] == "runs/table3/simple-random/geognn-fourier/h1/s0"
    assert 0 <= fourier["summary"]["success_rate"]["value"] <= 1
    table3 = (out / "tables.md").read_text().split("## Table III")[1]
    table3_before = table3.split("## Speed")[0]
    row = next(line for line in table3.splitlines() if line.startswith("| w. Fourier"))
    simple_sr = row.split("|")[4].strip()  # | variant | Acc | FT% | SR | ...
    assert simple_sr.split(" ")[0] == f"{fourier['summary']['success_rate']['value']:.3f}"
    assert "**A plumbing check, not results.**" in (out / "tables.md").read_text()
    assert (out / "results.json").is_file() and (out / "tables.md").is_file()
    stamps = {p: p.stat().st_mtime_ns for p in (out / "cells").rglob("*.json")}

    # a resumed run skips every finished cell
    def boom(*args):
        raise AssertionError("a finished cell ran again")

    monkeypatch.setattr(harness, "run_cell", boom)
    again = run_bench("smoke", only=TABLES, out=out, progress=False)
    # (compared as JSON: a map with no robot home has FT = NaN, and NaN != NaN)
    assert json.dumps(again["cells"], sort_keys=True) == json.dumps(
        results["cells"], sort_keys=True
    )
    assert stamps == {p: p.stat().st_mtime_ns for p in (out / "cells").rglob("*.json")}
    monkeypatch.undo()

    # a crashing cell is recorded as failed, with its traceback's tail, and the others run
    def crash(self, ctx):
        raise RuntimeError("simulated crash")

    (out / "cells" / "table2" / "simple" / "cnn" / "h1.json").unlink()
    (out / "cells" / "table2" / "simple" / "expert.json").unlink()
    monkeypatch.setattr(RolloutRecord, "run", crash)
    partial = run_bench("smoke", only=("table2",), out=out, progress=False)
    failed = [c for c in partial["cells"] if c["status"] == "failed"]
    assert {c["key"] for c in failed} == {"table2/simple/cnn/h1", "table2/simple/expert"}
    assert failed[0]["error"] == "RuntimeError: simulated crash"
    assert failed[0]["log_tail"][0].startswith("Traceback")
    assert failed[0]["log_tail"][-1] == "RuntimeError: simulated crash"
    md = (out / "tables.md").read_text()
    assert "  RuntimeError: simulated crash\n  ```" in md.split("## Failed cells")[1]
    # the subset run kept every other finished cell: Table III is still in the report
    assert partial["run"]["only"] == ["table2"]
    assert {c["key"] for c in partial["cells"]} == {c["key"] for c in results["cells"]}
    assert md.split("## Table III")[1].split("## Speed")[0] == table3_before
    assert "ours at hop = 1" in table3_before


def test_cli_bench_exit_code(tmp_path, capsys) -> None:
    from mrpp_agents.cli import main

    assert main(["bench", "--preset", "smoke", "--only", "table1", "--out", str(tmp_path)]) == 0
    assert "0 failed" in capsys.readouterr().out
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["preset"] == "smoke" and data["environment"]["torch"]


def test_ray_backend_on_a_local_instance(tmp_path) -> None:
    ray = pytest.importorskip("ray")
    try:
        results = run_bench("smoke", only=("table3",), backend="ray", out=tmp_path, progress=False)
    finally:
        ray.shutdown()
    # the data set, two training cells, the two variants in closed loop and their paired
    # comparison, each a Ray task
    assert [c["status"] for c in results["cells"]] == ["ok"] * 6
    assert sum(c["kind"] == "rollout" for c in results["cells"]) == 2


def test_subset_run_reports_every_finished_cell(tmp_path, monkeypatch, fake_cell) -> None:
    """``--only table1`` into a folder with Table II cells keeps them in results.json and
    tables.md, and removes a plot that no longer has data. The folder's records are in
    the format written before records were typed: an old folder resumes."""
    legacy = {
        "table2/simple/geognn/h1": {"table": "table2", "map_type": "simple", "model": "geognn",
                                    "hops": 1, "dataset": "simple-random", "maps": 2,
                                    "summary": {"success_rate": {"value": 0.611, "ci_low": 0.6,
                                                                 "ci_high": 0.62}}},
        "table1/simple-random/cnn/h1/s0": {"table": "table1", "dataset": "simple-random",
                                           "model": "cnn", "hops": 1, "seed": 0, "variant": None,
                                           "test_accuracy": 0.25, "val_accuracy": 0.25,
                                           "parameters": 1, "run_dir": "runs/x"},
    }  # fmt: skip
    for key, fields in legacy.items():
        path = tmp_path / "cells" / f"{key}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"key": key, **fields, "status": "ok", "error": None}))
    (tmp_path / "table3_ablation.png").write_bytes(b"stale")
    ran = []
    monkeypatch.setattr(harness, "run_cell", lambda c, p, o: ran.append(c.key) or fake_cell(c))
    results = run_bench("smoke", only=["table1"], out=tmp_path, progress=False)
    table1 = ["table1/simple-random/cnn/h1/s0", "table1/simple-random/geognn/h1/s0",
              "table1/simple-random/greedy", "table1/simple-random/greedy-safe"]  # fmt: skip
    compare = [f"compare/table1/simple-random/{pair}" for pair in (
        "cnn-h1--vs--greedy-safe", "geognn-h1--vs--greedy-safe", "geognn-h1--vs--cnn-h1",
        "geognn-h1-no-edges--vs--geognn-h1")]  # fmt: skip
    assert ran == ["data/simple-random", *table1[1:], *compare]  # cnn resumed
    keys = [c["key"] for c in results["cells"]]
    assert keys == ["data/simple-random", *table1, "table2/simple/geognn/h1", *compare]
    assert results["run"]["keys"] == ["data/simple-random", *table1, *compare]
    saved = json.loads((tmp_path / "results.json").read_text())
    assert [c["key"] for c in saved["cells"]] == keys
    md = (tmp_path / "tables.md").read_text()
    geo = next(ln for ln in md.split("## Table II")[1].splitlines() if ln.startswith("| GeoGNN"))
    assert "0.611 (0.700)" in geo
    cnn = next(ln for ln in md.split("## Table I ")[1].splitlines() if ln.startswith("| CNN"))
    assert "0.250 (0.780)" in cnn
    assert not (tmp_path / "table3_ablation.png").exists()
    assert (tmp_path / "table2_sr_ft.png").is_file()


def test_another_presets_folder_is_refused(tmp_path) -> None:
    (tmp_path / "results.json").write_text(json.dumps({"preset": "quick", "cells": []}))
    with pytest.raises(ValueError, match="holds a bench run of preset 'quick', not 'smoke'"):
        run_bench("smoke", only=["table1"], out=tmp_path, progress=False)


FAKE_FAILING = """
import sys
print("measuring ...")
for i in range(300):
    print(f"line {i}")
raise ValueError("broken sensor")
"""

FAKE_SLOW_MACHINE = """
import sys
from mrpp_agents.bench.speed.report import Figure, SpeedReport, Target
path = sys.argv[sys.argv.index("--json") + 1]
print("generation: 45 snapshots/s", "args:", *sys.argv[1:-2])
figure = Figure("generation simple-grid", "snapshots/s", 45.0, Target(">=", 100.0))
SpeedReport("data", (figure,), '{"n": 1}').write_json(path)
"""


def _fake_benchmark(tmp_path, monkeypatch, source: str) -> None:
    from mrpp_agents.bench.speed import BENCHMARKS, SpeedBenchmark

    (tmp_path / "fake_speed.py").write_text(source)
    monkeypatch.setenv("PYTHONPATH", f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    monkeypatch.setitem(BENCHMARKS, "data", SpeedBenchmark("data", "fake_speed", "fake"))


def test_failed_speed_cell_keeps_the_command_output(tmp_path, monkeypatch) -> None:
    _fake_benchmark(tmp_path, monkeypatch, FAKE_FAILING)
    record = harness.run_cell(SpeedRecord(name="data"), "smoke", str(tmp_path))
    assert record.failed
    assert record.error.startswith("CellError: `python -m fake_speed --snapshots 100` exited")
    assert record.log_tail[-1] == "ValueError: broken sensor"
    assert "line 299" in record.log_tail and "Traceback (most recent call last):" in record.log_tail
    assert len(record.log_tail) <= 200


def test_missed_speed_target_is_ok_with_target_met_false(tmp_path, monkeypatch) -> None:
    _fake_benchmark(tmp_path, monkeypatch, FAKE_SLOW_MACHINE)
    record = harness.run_cell(SpeedRecord(name="data"), "smoke", str(tmp_path))
    assert record.ok and record.target_met is False
    assert record.to_json()["target_met"] is False
    assert record.log_tail == ("generation: 45 snapshots/s args: --snapshots 100",)
    assert record.figures[0].met is False and json.loads(record.details) == {"n": 1}


def test_smoke_env_speed_cell_runs_the_torch_free_module(tmp_path) -> None:
    """The smoke preset skips VMAS, so its env cell runs ``python -m mrpp_agents.bench.speed.env_measure``
    (no torch import) single-threaded; the quick preset's runs the VMAS-capable module."""
    from pathlib import Path

    command = SpeedRecord(name="env").command(PRESETS["smoke"], Path("r.json"))
    assert command[1:3] == ["-m", "mrpp_agents.bench.speed.env_measure"]
    quick = SpeedRecord(name="env").command(PRESETS["quick"], Path("r.json"))
    assert quick[1:3] == ["-m", "mrpp_agents.bench.speed.env"]
    record = harness.run_cell(SpeedRecord(name="env"), "smoke", str(tmp_path))
    assert record.ok, record.log_tail
    assert ("env, labels off, 30 obstacles", "env-steps/s") in [
        (f.subject, f.quantity) for f in record.figures
    ]
    assert record.notes == ("VMAS comparison skipped: --skip-vmas",)
    meta = json.loads(record.details)["meta"]
    assert meta["steps"] == 100 and set(meta["threads"].values()) == {"1"}
    assert any("env-steps/s" in line for line in record.log_tail)
