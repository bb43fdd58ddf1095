"""``mrpp bench``: smoke preset end to end, resume, failed cells, the Ray backend."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("torch")

from mrpp_agents.bench import (  # noqa: E402
    PRESETS,
    harness,  # noqa: E402
    plan,
    run_bench,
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
    row = next(line for line in table3.splitlines() if line.startswith("| w. Fourier"))
    simple_sr = row.split("|")[4].strip()  # | variant | Acc | FT% | SR | ...
    assert simple_sr.split(" ")[0] == f"{fourier['summary']['success_rate']['value']:.3f}"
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

    # a crashing cell is recorded as failed and the others still run
    def crash(cell, preset, root):
        raise RuntimeError("simulated crash")

    (out / "cells" / "table2" / "simple" / "cnn" / "h1.json").unlink()
    (out / "cells" / "table2" / "simple" / "expert.json").unlink()
    monkeypatch.setitem(harness._RUNNERS, "table2", crash)
    partial = run_bench("smoke", only=("table2",), out=out, progress=False)
    failed = [c for c in partial["cells"] if c["status"] == "failed"]
    assert {c["key"] for c in failed} == {"table2/simple/cnn/h1", "table2/simple/expert"}
    assert "simulated crash" in failed[0]["error"]
    assert "failed" in (out / "tables.md").read_text()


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
    # two training cells and the two variants in closed loop, each a Ray task
    assert [c["status"] for c in results["cells"]] == ["ok"] * 4
    assert sum("summary" in c for c in results["cells"]) == 2
