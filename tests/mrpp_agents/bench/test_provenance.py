"""Bench provenance: a cell record proves itself against its run's files before it is
resumed or reported; one writer per ``--out``; a failed cell is always counted."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys

import pytest

pytest.importorskip("torch")

from mrpp_agents.bench import PRESETS, harness, run_bench  # noqa: E402
from mrpp_agents.bench.records import TrainRecord  # noqa: E402
from mrpp_agents.bench.results import folder_records  # noqa: E402
from mrpp_agents.cli import main  # noqa: E402

KEY = "table1/simple-random/geognn/h1/s0"
RUN_METRICS = f"runs/{KEY}/test_metrics.json"


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    """A smoke Table I run (data set, rules, two trained models, comparisons)."""
    out = tmp_path_factory.mktemp("provenance") / "bench"
    run_bench("smoke", only=("table1",), out=out, progress=False)
    return out


def _copy(bench, tmp_path):
    root = tmp_path / "bench"
    shutil.copytree(bench, root)
    return root


def _edit(root, change, key=KEY):
    path = root / "cells" / f"{key}.json"
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))
    return path


def _set_test_accuracy(value):
    return lambda d: d.update(test_accuracy=value)


def _outside_interval(d):
    d["test"]["accuracy"].update(value=0.999, ci_low=0.05, ci_high=0.30)


def _string_in_summary(d):
    d["test"]["accuracy"]["value"] = "0.9"


def _null_results(d):
    d.update(test_accuracy=None, val_accuracy=None, parameters=None, test=None)


EDITS = {
    "value": (
        _set_test_accuracy(0.999),
        rf"test_accuracy 0\.999, but the run's {RUN_METRICS} says 0\.\d+",
    ),
    "outside-interval": (
        _outside_interval,
        r"test accuracy\.value 0\.999 lies outside its own interval \[0\.05, 0\.3\]",
    ),
    "string": (_set_test_accuracy("0.9"), r"test_accuracy must be a number, got str '0\.9'"),
    "string-in-summary": (
        _string_in_summary,
        r"summary accuracy\.value must be a number, got str '0\.9'",
    ),
    "bool": (_set_test_accuracy(True), r"test_accuracy must be a number, got bool"),
    "out-of-range": (_set_test_accuracy(1.5), r"test_accuracy must lie in \[0, 1\], got 1\.5"),
    "null-results-ok": (_null_results, r"test_accuracy is null, but the status is 'ok'"),
    "other-preset": (
        lambda d: d.update(preset_sha256="0" * 64),
        r"preset_sha256 000000000000… is not this run's preset 'smoke'",
    ),
}


def test_a_valid_folder_proves_itself(bench) -> None:
    records, unreadable = folder_records(bench, PRESETS["smoke"])
    assert unreadable == ()
    record = next(r for r in records if r.key == KEY)
    assert dict(record.sources)[RUN_METRICS]  # sealed with its run files' SHA-256
    assert len(record.preset_sha256) == 64
    truth = json.loads((bench / RUN_METRICS).read_text())
    assert record.test_accuracy == truth["test_accuracy"]


@pytest.mark.parametrize("edit", sorted(EDITS))
def test_an_edited_record_is_never_reported(bench, tmp_path, edit) -> None:
    """Each edit of the issue's fault injection (and a few more) is refused when the
    report reads the folder, naming the record file and the field."""
    change, message = EDITS[edit]
    root = _copy(bench, tmp_path)
    path = _edit(root, change)
    preset = (PRESETS["smoke"],) if edit == "other-preset" else ()  # what run_bench passes
    records, unreadable = folder_records(root, *preset)
    assert KEY not in {r.key for r in records}
    [why] = unreadable
    assert why.startswith(str(path)) and re.search(message, why), why


def test_a_changed_run_file_or_a_moved_record_is_refused(bench, tmp_path) -> None:
    root = _copy(bench, tmp_path)
    metrics = json.loads((root / RUN_METRICS).read_text())
    (root / RUN_METRICS).write_text(json.dumps({**metrics, "test_robots": 1}))
    _, unreadable = folder_records(root)
    assert [re.sub(r"^\S+: ", "", u) for u in unreadable] == [
        f"sources: {RUN_METRICS} has changed since the record was written (SHA-256 differs)"
    ]
    root = _copy(bench, tmp_path / "moved")
    moved = root / "cells" / "table1" / "simple-random" / "geognn" / "h1" / "s7.json"
    shutil.copy(root / "cells" / f"{KEY}.json", moved)
    _, unreadable = folder_records(root)
    assert len(unreadable) == 1 and f"the record of cell {KEY!r} belongs in" in unreadable[0]


def test_resume_reruns_a_record_that_disagrees_with_its_run(bench, tmp_path, monkeypatch) -> None:
    root = _copy(bench, tmp_path)
    _edit(root, _set_test_accuracy(0.999))
    real, ran = harness.run_cell, []

    def spy(cell, preset, out):
        ran.append(cell.key)
        return real(cell, preset, out)

    monkeypatch.setattr(harness, "run_cell", spy)
    results = run_bench("smoke", only=("table1",), out=root, progress=False)
    assert ran == [KEY]
    cell = next(c for c in results["cells"] if c["key"] == KEY)
    truth = json.loads((root / RUN_METRICS).read_text())
    assert cell["status"] == "ok" and cell["test_accuracy"] == truth["test_accuracy"] != 0.999
    assert results["unreadable"] == []


HOLD = """
import sys
from mrpp_agents.bench.lock import bench_lock
with bench_lock(sys.argv[1]):
    print("held", flush=True)
    sys.stdin.read()
"""


def test_a_second_bench_on_the_same_out_fails_up_front(tmp_path, capsys) -> None:
    out = tmp_path / "bench"
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(out)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        code = main(["bench", "--preset", "smoke", "--only", "table1", "--out", str(out)])
        err = capsys.readouterr().err
    finally:
        holder.communicate("")
    assert code == 2
    assert err.count("\n") == 1, err
    assert f"--out {out} is in use by another mrpp bench (pid {holder.pid} on " in err
    assert not (out / "cells").exists()  # nothing was read or written there
    # the lock goes with its holder: the next run may write
    assert holder.returncode == 0


def test_a_cell_that_failed_is_counted_even_if_its_record_was_replaced(
    tmp_path, monkeypatch, capsys, fake_cell
) -> None:
    """The issue's race: the second run's cell failed, then the first run wrote an "ok"
    record of that cell; the second run must still say "1 failed" and exit 1."""

    def fake(cell, preset, out):
        if isinstance(cell, TrainRecord) and cell.model == "cnn":
            return cell.failure("CheckpointError: runs/... already holds a run")
        return fake_cell(cell)

    save = harness._save_record

    def save_then_overwritten(root, record):
        save(root, record)
        if record.failed and record.key.endswith("/cnn/h1/s0"):  # the other writer wins
            ok = record.finished(test_accuracy=0.5, val_accuracy=0.5, parameters=1,
                                 run_dir=f"runs/{record.key}")  # fmt: skip
            save(root, ok)

    monkeypatch.setattr(harness, "run_cell", fake)
    monkeypatch.setattr(harness, "_save_record", save_then_overwritten)
    code = main(["bench", "--preset", "smoke", "--only", "table1", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert ", 1 failed," in out and code == 1
    assert "  failed: table1/simple-random/cnn/h1/s0" in out


def test_a_dagger_record_agrees_with_its_runs_progress(tmp_path) -> None:
    from mrpp_agents.bench.records import DaggerRecord, RecordError, read_record
    from mrpp_agents.bench.records.base import RunContext
    from mrpp_agents.bench.records.checks import seal

    cell = DaggerRecord(map_type="simple", model="geognn", hops=1, dataset="simple-random")
    run = tmp_path / "runs" / cell.key
    run.mkdir(parents=True)
    rows = [{"round": 0, "val_success_rate": 0.4}, {"round": 1, "val_success_rate": 0.6}]
    (run / "progress.json").write_text(json.dumps({"rows": rows, "best": rows[1]}))
    (run / "best.pt").write_bytes(b"weights")
    done = cell.finished(run_dir=f"runs/{cell.key}", init_run="runs/bc", best_round=1,
                         init_val_success_rate=0.4, best_val_success_rate=0.6)  # fmt: skip
    harness._save_record(tmp_path, seal(done, RunContext(PRESETS["smoke"], tmp_path)))
    path = tmp_path / "cells" / f"{cell.key}.json"
    assert read_record(path, tmp_path, PRESETS["smoke"]).best_round == 1
    _edit(tmp_path, lambda d: d.update(best_val_success_rate=0.9), key=cell.key)
    with pytest.raises(RecordError, match=r"best_val_success_rate 0\.9, but the run's .*progress"):
        read_record(path, tmp_path, PRESETS["smoke"])
