"""Tests of ``mrpp_agents.bench.report`` and ``mrpp_agents.bench.paper_numbers``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from PIL import Image

pytest.importorskip("torch")

from mrpp_agents.bench import PRESETS, BenchResults  # noqa: E402
from mrpp_agents.bench import paper_numbers as paper  # noqa: E402
from mrpp_agents.bench.records import (  # noqa: E402
    DataRecord,
    Estimate,
    RolloutRecord,
    SpeedRecord,
    Summary,
    TrainRecord,
)
from mrpp_agents.bench.report import main, render_markdown, seed_stats, write_report  # noqa: E402
from mrpp_agents.bench.speed.report import Figure, Target  # noqa: E402

QUICK = Path(__file__).resolve().parents[3] / "results" / "quick"
ENV = (("python", "3.11.7"), ("torch", "2.13.0"), ("numpy", "1.26.4"),
       ("platform", "Linux-x86_64"), ("cpu", "x86_64"), ("device", "cpu"))  # fmt: skip


def _summary(sr, ft) -> Summary:
    def m(v, lo=None, hi=None):
        return Estimate(v, v - 0.02 if lo is None else lo, v + 0.02 if hi is None else hi)

    return Summary(
        (
            ("success_rate", m(sr)),
            ("flowtime_increase_success", m(ft)),
            ("flowtime_increase_all", m(ft + 0.05)),
            ("all_success_rate", m(sr / 2)),
            ("collisions_per_robot", m(0.0, 0.0, 0.0)),
            ("makespan", m(120.0, 110.0, 130.0)),
            ("decision_latency_ms_step", m(3.0, 2.5, 3.5)),
            ("decision_latency_ms_robot", m(0.2, 0.15, 0.25)),
        )
    )


def _t1(ds, model, hops, seed, acc=None, error=None, table="table1", variant=None):
    cell = TrainRecord(table=table, dataset=ds, model=model, hops=hops, seed=seed,
                       variant=variant)  # fmt: skip
    if error is not None:
        return cell.failure(error, ("Traceback (most recent call last):", "  File x", error))
    return cell.finished(test_accuracy=acc, val_accuracy=acc, parameters=1, run_dir="runs/x")


def _roll(map_type, model, hops=None, sr=0.5, ft=0.2, error=None, **kw):
    cell = RolloutRecord(table=kw.pop("table", "table2"), map_type=map_type, model=model,
                         hops=hops, dataset=None if model == "expert" else f"{map_type}-random",
                         **kw)  # fmt: skip
    if error is not None:
        return cell.failure(error)
    return cell.finished(summary=_summary(sr, ft), maps=20, run_dir="runs/y")


def _speed(name, figures, error=None):
    cell = SpeedRecord(name=name)
    if error is not None:
        return cell.failure(error, ("step 1", "step 2", "Traceback", "OSError: disk full"))
    return cell.finished(figures=tuple(figures), details="{}", log_tail=("ok",))


def _results(records, preset="smoke") -> BenchResults:
    return BenchResults(preset=PRESETS[preset], environment=ENV, records=tuple(records))


def _records():
    return [
        DataRecord(dataset="simple-random").finished(snapshots=40, bytes_per_snapshot=8000.0),
        # GeoGNN simple-random h2: three seeds, best 0.812 (mean 0.8).
        _t1("simple-random", "geognn", 2, 0, 0.791),
        _t1("simple-random", "geognn", 2, 1, 0.812),
        _t1("simple-random", "geognn", 2, 2, 0.797),
        # The harness records the preset's hops for CNN (hops 2 here): it still goes in 1hop.
        _t1("simple-random", "cnn", 2, 0, 0.654),
        _t1("simple-random", "magat", 2, 0, error="Boom: OOM"),
        # g-GNN: one seed failed, one ok.
        _t1("simple-random", "ggnn", 2, 0, 0.701),
        _t1("simple-random", "ggnn", 2, 1, error="ValueError: nan loss"),
        _roll("simple", "expert", sr=0.98, ft=0.0),
        _roll("simple", "geognn", 2, sr=0.611, ft=0.251),
        _roll("simple", "cnn", 1, error="RuntimeError: no finished training run for x"),
        _t1("simple-random", "geognn", 2, 0, 0.733, table="table3", variant="none"),
        _t1("simple-random", "geognn", 2, 0, 0.744, table="table3", variant="fourier"),
        _speed(
            "env",
            [Figure("env, labels off, 30 obstacles", "env-steps/s", 1400.0, Target(">=", 1000.0))],
        ),  # fmt: skip
    ]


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
    written = write_report(_results(_records(), "quick"), tmp_path)
    names = [p.name for p in written]
    assert names[0] == "tables.md"
    assert {"table1_accuracy.png", "table2_sr_ft.png", "table3_ablation.png"} <= set(names)
    for p in written[1:]:
        with Image.open(p) as im:
            im.verify()
        with Image.open(p) as im:
            assert im.format == "PNG" and im.size[0] > 100

    md = (tmp_path / "tables.md").read_text()
    assert "preset `quick`" in md and "Seeds: 0" in md
    assert "torch 2.13.0" in md and "python 3.11.7" in md and "device `cpu`" in md
    assert "- Cells: 14 (11 ok, 3 failed)" in md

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

    speed = md.split("## Speed", 1)[1]
    assert "| env, labels off, 30 obstacles | env-steps/s | 1,400 | ≥ 1,000: met |" in speed
    assert "- Speed targets: all 1 met" in md
    # Footnotes carry the errors and the last lines of the traceback.
    failures = md.split("## Failed cells", 1)[1]
    assert "`table1/simple-random/magat/h2/s0`: Boom: OOM" in failures
    assert "`table1/simple-random/ggnn/h2/s1`: ValueError: nan loss" in failures
    assert "no finished training run" in failures
    assert "  Traceback (most recent call last):" in failures


def test_budget_and_plumbing_note():
    smoke = render_markdown(_results([], "smoke"))
    head = smoke.split("## Table I", 1)[0]
    assert "**A plumbing check, not results.**" in head
    assert "2 optimizer steps" in head and "40 snapshots" in head and "on 2 maps" in head
    budget = next(ln for ln in head.splitlines() if ln.startswith("- Budget:"))
    assert "1 data set × 40 snapshots (5-robot teams, 10 obstacles)" in budget
    assert "1 epoch × 2 iterations × 4 snapshots = 2 optimizer steps per run" in budget
    assert "(the paper: 100,000)" in budget and "seeds 0" in budget
    assert "closed loop on 2 maps per map type (the paper: 500)" in budget
    quick = render_markdown(_results([], "quick"))
    assert "plumbing check" not in quick
    assert "= 150 optimizer steps per run" in quick


def test_speed_section_names_missed_targets_and_failed_output(tmp_path):
    records = [
        _speed("env", [Figure("env, labels on, 30 obstacles", "env-steps/s", 250.5,
                              Target(">=", 400.0)),
                       Figure("expert build, 30 obstacles", "ms", 3.0, Target("<=", 50.0))]),
        _speed("data", [], error="CellError: `python -m x` exited with status 1"),
        _speed("policy", [Figure(m, q, v) for m in ("cnn", "geognn, 2 hops")
                          for q, v in (("parameters", 714857.0), ("team inference ms", 7.5))]),
    ]  # fmt: skip
    written = write_report(_results(records), tmp_path)
    assert [p.name for p in written] == ["tables.md"]  # no plot without data
    md = written[0].read_text()
    assert (
        "- Speed targets: 1 of 2 not met — env, labels on, 30 obstacles: 250.5 "
        "env-steps/s (target ≥ 400)\n" in md
    )
    speed = md.split("## Speed", 1)[1].split("## Failed cells")[0]
    assert "| env, labels on, 30 obstacles | env-steps/s | 250.5 | ≥ 400: **not met** |" in speed
    assert "| expert build, 30 obstacles | ms | 3 | ≤ 50: met |" in speed
    assert "### `data` — data sets and loading: failed [F1]" in speed
    # a full grid without targets becomes one row per network
    assert "| measured | parameters | team inference ms |" in speed
    assert "| geognn, 2 hops | 714,857 | 7.5 |" in speed
    assert len(speed.splitlines()) < 40
    failures = md.split("## Failed cells", 1)[1]
    assert "- [F1] `speed/data`: CellError: `python -m x` exited with status 1" in failures
    assert "  step 2\n  Traceback\n  OSError: disk full\n  ```" in failures
    # Tables are still laid out, every cell empty on our side.
    assert "— (0.850)" in md


def test_stale_plot_is_removed(tmp_path):
    write_report(_results(_records()), tmp_path)
    assert (tmp_path / "table2_sr_ft.png").is_file()
    write_report(_results([r for r in _records() if r.table != "table2"]), tmp_path)
    assert not (tmp_path / "table2_sr_ft.png").exists()
    assert (tmp_path / "table1_accuracy.png").is_file()


def test_unreadable_records_are_listed_not_fatal():
    results = BenchResults.from_json(
        {"preset": "smoke", "environment": {}, "cells": [{"key": "t", "table": "table9"}, 3]}
    )
    md = render_markdown(results)
    assert "preset `smoke`" in md and "Unreadable records (skipped):" in md
    assert "unknown table 'table9'" in md
    assert "preset `?`" in render_markdown({})


@pytest.mark.parametrize("preset", ["quick", "cpu"])
def test_checked_in_reports_are_current(tmp_path, preset):
    """results/<preset>/tables.md is what the current report renders from its
    results.json: re-rendering changes nothing (the README quotes these files)."""
    folder = QUICK.parent / preset
    main([str(folder / "results.json"), str(tmp_path)])
    assert (tmp_path / "tables.md").read_text() == (folder / "tables.md").read_text()


def test_main_cli(tmp_path, capsys):
    path = tmp_path / "results.json"
    path.write_text(json.dumps(_results(_records()).to_json()))
    assert main([str(path)]) == 0
    assert (tmp_path / "tables.md").exists()
    assert "tables.md" in capsys.readouterr().out


def test_subject_names_keep_what_distinguishes_them():
    """A DAgger run and a run without edges never read as their BC / full-graph twin
    (the closed-loop DAgger − BC rows once read "CNN h2 | CNN h2")."""
    from mrpp_agents.bench.report.evidence import subject_name

    assert subject_name("geognn-h2") == "GeoGNN h2"
    assert subject_name("geognn-h2-no-edges") == "GeoGNN h2, no edges"
    assert subject_name("cnn-h2-dagger") == "CNN h2, DAgger"
    assert subject_name("geognn-none-h2") == "GeoGNN (none) h2"
    assert subject_name("greedy-safe") == "greedy-safe"
