"""The frozen-encoder protocol in the harness (the ``cpu`` preset's cells), end to end on
a tiny preset: stage-1 CNN + feature cache, heads at several seeds, GeoGNN variants,
closed loop for the preset's Table II models, paired comparisons, the report."""

from __future__ import annotations

import dataclasses
import json

import pytest

pytest.importorskip("torch")

from mrpp_agents.bench import (  # noqa: E402
    PRESETS,
    harness,  # noqa: E402
    plan,
    run_bench,
)
from mrpp_agents.dagger import DaggerConfig  # noqa: E402
from mrpp_agents.frozen import HeadConfig  # noqa: E402

TINY = dataclasses.replace(
    PRESETS["smoke"],
    name="frozen-smoke",
    seeds=(0, 1),
    head=HeadConfig(steps=6, batch_size=4, eval_every=3),
    head_variants=("none",),
    table2_models=("geognn",),
    dagger=DaggerConfig(rounds=1, episodes_per_round=1, steps_per_round=2, val_maps=1),
    plumbing_check=True,
)


def test_cpu_preset_plans_the_frozen_protocol() -> None:
    stages = plan(PRESETS["cpu"])
    kinds = [sorted({type(c).kind for c in s}) for s in stages]
    assert kinds == [
        ["data"], ["encoder", "rule"], ["head"], ["rollout"], ["compare", "speed"]
    ]  # fmt: skip
    keys = {c.key for s in stages for c in s}
    assert "encoder/walls-grid" in keys and "table1/walls-grid/geognn-fourier/h2/s2" in keys
    assert "table2/walls/geognn/h2/no-edges" in keys and "table2/walls/magat/h2" not in keys
    assert "compare/table1/walls-grid/geognn-fourier-h2--vs--geognn-none-h2" in keys
    assert not any(k.startswith("table3/") for k in keys)  # variants are Table I heads


def test_frozen_preset_end_to_end(tmp_path, monkeypatch) -> None:
    monkeypatch.setitem(harness.PRESETS, TINY.name, TINY)
    results = run_bench(TINY.name, only=("table1", "table2"), out=tmp_path, progress=False)
    cells = {c["key"]: c for c in results["cells"]}
    bad = {k: c["error"] for k, c in cells.items() if c["status"] != "ok"}
    assert not bad, bad
    encoder = cells["encoder/simple-random"]
    assert (tmp_path / encoder["cache_dir"] / "cache.json").is_file()
    head = cells["table1/simple-random/geognn/h1/s1"]
    assert head["kind"] == "head" and head["edge_drop"] is not None
    config = json.loads((tmp_path / head["run_dir"] / "config.json").read_text())
    assert config["training"]["protocol"] == "frozen-encoder" and config["training"]["seed"] == 1
    assert cells["table1/simple-random/geognn-none/h1/s0"]["kind"] == "head"
    diff = cells["compare/table1/simple-random/geognn-h1--vs--cnn-h1"]
    assert diff["seeds"] == [0, 1]
    assert "table2/simple/geognn/h1/no-edges" in cells and "table2/simple/cnn/h1" not in cells
    # DAgger from the head run, evaluated beside it, with the paired difference
    dag = cells["dagger/simple/geognn/h1"]
    assert (
        dag["init_run"] == cells["table1/simple-random/geognn/h1/s0"]["run_dir"]
        or dag["init_run"] == cells["table1/simple-random/geognn/h1/s1"]["run_dir"]
    )
    assert cells["table2/simple/geognn/h1/dagger"]["run_dir"] == dag["run_dir"]
    assert "compare/table2/simple/geognn-h1-dagger--vs--geognn-h1" in cells
    md = (tmp_path / "tables.md").read_text()
    table1 = md.split("## Table I ")[1].split("\n## ")[0]
    for row in ("| CNN (end to end)", "| GeoGNN (none)", "| CNN ", "| GeoGNN "):
        assert row in table1, row
    assert "| GeoGNN (dagger)" in md.split("## Table II")[1]


def test_a_communicating_stage_1_freezes_a_geognns_encoder(tmp_path, monkeypatch) -> None:
    """``stage1_model="geognn"`` (the ``cpu-comm`` preset): stage 1 is GeoGNN end to end
    at ``table2_hops``, and every head is trained on *its* encoder's features."""
    assert PRESETS["cpu-comm"].stage1_model == "geognn"
    assert (
        dataclasses.replace(PRESETS["cpu-comm"], name="cpu", stage1_model="cnn") == PRESETS["cpu"]
    )
    assert "stage1_model" not in PRESETS["cpu"].to_json()  # the cpu preset's hash is kept
    with pytest.raises(ValueError, match="stage1_model"):
        dataclasses.replace(TINY, stage1_model="lstm")
    comm = dataclasses.replace(TINY, name="frozen-comm-smoke", seeds=(0,), stage1_model="geognn")
    monkeypatch.setitem(harness.PRESETS, comm.name, comm)
    results = run_bench(comm.name, only=("table1",), out=tmp_path, progress=False)
    cells = {c["key"]: c for c in results["cells"]}
    bad = {k: c["error"] for k, c in cells.items() if c["status"] != "ok"}
    assert not bad, bad
    encoder = cells["encoder/simple-random"]
    assert encoder["model"] == "geognn" and encoder["hops"] == 1
    stage1 = json.loads((tmp_path / encoder["run_dir"] / "config.json").read_text())
    assert stage1["model"]["name"] == "geognn" and stage1["model"]["hops"] == 1
    head = cells["table1/simple-random/cnn/h1/s0"]
    cache = json.loads((tmp_path / encoder["cache_dir"] / "cache.json").read_text())
    head_config = json.loads((tmp_path / head["run_dir"] / "config.json").read_text())
    assert head_config["encoder"]["run"] == cache["encoder"]["run"]
    md = (tmp_path / "tables.md").read_text()
    assert "| GeoGNN (end to end)" in md and "one GeoGNN per data set" in md
