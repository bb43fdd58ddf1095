"""Tests of ``mrpp_agents.bench.report`` and ``mrpp_agents.bench.paper_numbers``."""

from __future__ import annotations

import json

import pytest
from PIL import Image

from mrpp_agents.bench import paper_numbers as paper
from mrpp_agents.bench.report import main, render_markdown, seed_stats, write_report


def _m(value, lo=None, hi=None):
    lo = value - 0.02 if lo is None else lo
    hi = value + 0.02 if hi is None else hi
    return {"value": value, "ci_low": lo, "ci_high": hi}


def _summary(sr, ft):
    return {
        "success_rate": _m(sr),
        "flowtime_increase_success": _m(ft),
        "flowtime_increase_all": _m(ft + 0.05),
        "all_success_rate": _m(sr / 2),
        "collisions_per_robot": _m(0.0, 0.0, 0.0),
        "makespan": _m(120.0, 110.0, 130.0),
        "decision_latency_ms_step": _m(3.0, 2.5, 3.5),
        "decision_latency_ms_robot": _m(0.2, 0.15, 0.25),
    }


def _t1(ds, model, hops, seed, acc, status="ok", error=None):
    return {
        "key": f"table1/{ds}/{model}/h{hops}/s{seed}",
        "table": "table1",
        "dataset": ds,
        "model": model,
        "hops": hops,
        "seed": seed,
        "variant": None,
        "status": status,
        "error": error,
        "test_accuracy": acc if status == "ok" else None,
        "val_accuracy": acc if status == "ok" else None,
        "seconds": 1.0,
        "run_dir": "runs/x",
    }


def _results():
    cells = [
        # GeoGNN simple-random h2: three seeds, best 0.812 (mean 0.8).
        _t1("simple-random", "geognn", 2, 0, 0.791),
        _t1("simple-random", "geognn", 2, 1, 0.812),
        _t1("simple-random", "geognn", 2, 2, 0.797),
        # The harness records the preset's hops for CNN (hops 2 here): it still goes in 1hop.
        _t1("simple-random", "cnn", 2, 0, 0.654),
        _t1("simple-random", "magat", 2, 0, None, status="failed", error="Traceback\nBoom: OOM"),
        # g-GNN: one seed failed, one ok.
        _t1("simple-random", "ggnn", 2, 0, 0.701),
        _t1("simple-random", "ggnn", 2, 1, None, status="failed", error="ValueError: nan loss"),
        {
            "key": "table2/simple/expert",
            "table": "table2",
            "map_type": "simple",
            "model": "expert",
            "status": "ok",
            "error": None,
            "maps": 20,
            "run_dir": "expert",
            "summary": _summary(0.98, 0.0),
        },
        {
            "key": "table2/simple/geognn/h2",
            "table": "table2",
            "map_type": "simple",
            "model": "geognn",
            "hops": 2,
            "dataset": "simple-random",
            "status": "ok",
            "error": None,
            "maps": 20,
            "run_dir": "runs/y",
            "summary": _summary(0.611, 0.251),
        },
        {
            "key": "table2/simple/cnn/h1",
            "table": "table2",
            "map_type": "simple",
            "model": "cnn",
            "hops": 1,
            "status": "failed",
            "error": "RuntimeError: no finished table1 run for simple-random/cnn/h1",
        },
        {
            "key": "table3/simple-random/geognn-none/h2/s0",
            "table": "table3",
            "dataset": "simple-random",
            "model": "geognn",
            "variant": "none",
            "hops": 2,
            "seed": 0,
            "status": "ok",
            "error": None,
            "test_accuracy": 0.733,
        },
        {
            "key": "table3/simple-random/geognn-fourier/h2/s0",
            "table": "table3",
            "dataset": "simple-random",
            "model": "geognn",
            "variant": "fourier",
            "hops": 2,
            "seed": 0,
            "status": "ok",
            "error": None,
            "test_accuracy": 0.744,
        },
        {
            "key": "speed/env",
            "table": "speed",
            "name": "env",
            "status": "ok",
            "figures": {"env_steps_per_s_labels_off": 1400.0},
        },
        # Malformed entries must not crash the report.
        {"key": "table1/broken", "table": "table1"},
        "not a dict",
    ]
    return {
        "preset": "smoke",
        "environment": {
            "python": "3.11.7",
            "torch": "2.13.0",
            "numpy": "1.26.4",
            "platform": "Linux-x86_64",
            "cpu": "x86_64",
            "device": "cpu",
        },
        "config": {},
        "seeds": [0, 1, 2],
        "cells": cells,
    }


def _row(md: str, table_title: str, label: str) -> list[str]:
    """Cells of the first row starting with ``| label |`` after ``table_title``."""
    section = md.split(table_title, 1)[1]
    for line in section.splitlines():
        if line.startswith(f"| {label} |"):
            return [c.strip() for c in line.strip("|").split("|")]
    raise AssertionError(f"no row {label!r} in {table_title!r}")


def _header_row(md: str, table_title: str) -> list[str]:
    section = md.split(table_title, 1)[1]
    line = next(ln for ln in section.splitlines() if ln.startswith("| "))
    return [c.strip() for c in line.strip("|").split("|")]


def test_paper_numbers_transcription():
    assert paper.TABLE1[("simple-grid", "geognn", 3)] == 0.850
    assert paper.TABLE1[("complex-random", "cnn", 1)] == 0.764
    assert ("simple-grid", "cnn", 2) not in paper.TABLE1
    assert len(paper.TABLE1) == 4 * (1 + 4 * 3)
    assert paper.table1("simple-random", "cnn", 0) == 0.780
    assert paper.TABLE2[("simple", "geognn", 2)] == {
        "success_rate": 0.705,
        "flowtime_increase": 0.327,
    }
    assert paper.TABLE2[("complex", "cnn", 1)]["flowtime_increase"] == pytest.approx(0.474)
    assert len(paper.TABLE2) == 2 * (1 + 4 * 3)
    assert paper.TABLE3[("complex-random", "rbf")] == 0.794
    assert paper.table3("simple-random", "fourier") is None
    assert paper.table3("simple-random", "none", hops=1) is None
    # Table III's full model equals Tables I and II at hop 2.
    for mt, ds in paper.TABLE3_DATASET_OF_MAP.items():
        assert paper.TABLE3[(ds, "bbf-sbf")] == paper.TABLE1[(ds, "geognn", 2)]
        assert paper.TABLE3_ROLLOUT[(mt, "bbf-sbf")] == paper.TABLE2[(mt, "geognn", 2)]


def test_seed_stats_best_of_seeds():
    st = seed_stats([0.7, 0.9, 0.8, float("nan"), None], [0, 1, 2, 3, 4])
    assert st.best == 0.9 and st.best_seed == 1 and st.n == 3
    assert st.mean == pytest.approx(0.8)
    assert (st.low, st.high) == (0.7, 0.9)
    assert seed_stats([]) is None and seed_stats([None]) is None


def test_tables_md_layout(tmp_path):
    written = write_report(_results(), tmp_path)
    names = [p.name for p in written]
    assert names[0] == "tables.md"
    assert {"table1_accuracy.png", "table2_sr_ft.png", "table3_ablation.png"} <= set(names)
    for p in written[1:]:
        with Image.open(p) as im:
            im.verify()
        with Image.open(p) as im:
            assert im.format == "PNG" and im.size[0] > 100

    md = (tmp_path / "tables.md").read_text()
    # Header.
    assert "preset `smoke`" in md
    assert "Seeds: 0, 1, 2" in md
    assert "torch 2.13.0" in md and "python 3.11.7" in md and "device `cpu`" in md

    t1 = "## Table I"
    head = _header_row(md, t1)
    col_h2 = head.index("simple-random 2hop")
    col_h1 = head.index("simple-random 1hop")
    geo = _row(md, t1, "GeoGNN")
    assert geo[col_h2] == "0.812 (0.827)"  # best of seeds, paper beside
    assert geo[col_h1] == "— (0.819)"  # not run
    assert geo[head.index("complex-grid 3hop")] == "— (0.817)"
    cnn = _row(md, t1, "CNN")
    assert cnn[col_h1] == "0.654 (0.780)"
    assert cnn[col_h2] == "— (—)"
    magat = _row(md, t1, "MAGAT")
    assert magat[col_h2].startswith("failed [F") and magat[col_h2].endswith("(0.804)")
    ggnn = _row(md, t1, "g-GNN")
    assert ggnn[col_h2].startswith("0.701 [F") and ggnn[col_h2].endswith("(0.813)")
    # Mean ± std over seeds in the detail table.
    assert "0.800 ± 0.009" in md and "[0.791–0.812]" in md

    t2 = "## Table II"
    head2 = _header_row(md, t2)
    geo2 = _row(md, t2, "GeoGNN")
    assert geo2[head2.index("simple FT% 2hop")] == "25.1 (32.7)"
    assert geo2[head2.index("simple SR 2hop")] == "0.611 (0.705)"
    assert geo2[head2.index("complex SR 3hop")] == "— (0.680)"
    cnn2 = _row(md, t2, "CNN")
    assert cnn2[head2.index("simple SR 1hop")].startswith("failed [F")
    expert = _row(md, t2, "Expert (reference)")
    assert expert[head2.index("simple SR 1hop")] == "0.980"
    assert "0.611 [0.591, 0.631]" in md  # CI in the detail table

    t3 = "## Table III"
    head3 = _header_row(md, t3)
    acc = head3.index("simple Acc")
    assert _row(md, t3, "w.o. Nghb")[acc] == "0.733 (0.800)"
    assert _row(md, t3, "w. RBF")[acc] == "— (0.811)"
    # Full model falls back on Table I's GeoGNN h2 (same configuration).
    assert _row(md, t3, "w. BBF-SBF")[acc] == "0.812‡ (0.827)"
    assert _row(md, t3, "w. BBF-SBF")[head3.index("simple SR")] == "0.611‡ (0.705)"
    assert _row(md, t3, "w. Fourier (ours only)")[acc] == "0.744 (—)"

    assert "- env: env_steps_per_s_labels_off = 1400" in md
    # Footnotes carry the errors (last traceback line).
    assert "`table1/simple-random/magat/h2/s0`: Boom: OOM" in md
    assert "`table1/simple-random/ggnn/h2/s1`: ValueError: nan loss" in md
    assert "no finished table1 run" in md


def test_speed_only_and_empty(tmp_path):
    res = {
        "preset": "smoke",
        "environment": {"device": "cpu"},
        "seeds": [0],
        "cells": [
            {"key": "speed/env", "table": "speed", "name": "env", "status": "ok",
             "figures": {"a": 1.5, "b": 2}},
            {"key": "speed/data", "table": "speed", "name": "data", "status": "failed",
             "error": "FileNotFoundError: benchmarks/data_speed.py"},
            {"key": "speed/policy", "table": "speed", "name": "policy", "status": "ok",
             "figures": {
                 "rows": [{"model": "geognn", "hops": 2, "parameters": 826217,
                           "config": {"arena_size": 20.0}}],
                 "checks": [{"name": "env labels on", "value": 948.5, "target": ">= 400",
                             "pass": True},
                            {"check": "size", "pass": False}],
             }},
        ],
    }  # fmt: skip
    written = write_report(res, tmp_path / "speed")
    assert [p.name for p in written] == ["tables.md"]
    md = written[0].read_text()
    assert "- env: a = 1.5" in md and "- env: b = 2" in md
    assert "- data: failed [F1]" in md and "FileNotFoundError" in md
    # Nested figures are flattened; checks become one pass/FAIL line; config is left out.
    assert "- policy: rows[geognn/h2].parameters = 826217" in md
    assert "- policy: checks[env labels on] = 948.5 (>= 400) pass" in md
    assert "- policy: checks[size] = FAIL" in md
    assert "arena_size" not in md
    # Tables are still laid out, every cell empty on our side.
    assert "— (0.850)" in md
    # Entirely empty / malformed inputs.
    assert "preset `?`" in render_markdown({})
    assert write_report({"cells": None}, tmp_path / "empty")[0].exists()
    assert write_report([], tmp_path / "weird")[0].exists()  # type: ignore[arg-type]


def test_main_cli(tmp_path, capsys):
    path = tmp_path / "results.json"
    path.write_text(json.dumps(_results()))
    assert main([str(path)]) == 0
    assert (tmp_path / "tables.md").exists()
    assert "tables.md" in capsys.readouterr().out
