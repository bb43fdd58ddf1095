"""Checkpoint files and the run-directory lifecycle: refusals, checksums, resume guard."""

from __future__ import annotations

import json
import os
import pickle
import shutil
import traceback
import warnings
from dataclasses import dataclass
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from checkpoint_support import started_run  # noqa: E402

from mrpp_agents.policies.pretrained import PRETRAINED, pretrained_path  # noqa: E402
from mrpp_agents.runs.checkpoint import (  # noqa: E402
    BEST_FILE,
    CHECKSUM_FILE,
    LAST_FILE,
    CheckpointError,
    UnverifiedCheckpointWarning,
    load_network,
    load_safely,
    read_checksums,
    save_checkpoint,
    sha256_file,
)
from mrpp_agents.runs.rundir import (  # noqa: E402
    ResumeError,
    RunDir,
    deterministic,
    main,
    resume_settings,
)

ADVICE = (
    "weights_only=False",
    "weights_only` set to `False",
    "will likely succeed",
    "safe_globals",
)


class Payload:
    """Unpickling this creates the directory ``marker`` (proof that code ran)."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


_run = started_run


def _no_advice(error: BaseException) -> None:
    """Neither the message nor the printed traceback repeats torch's retry advice."""
    printed = "".join(traceback.format_exception(error))
    for advice in ADVICE:
        assert advice not in printed, advice


# --------------------------------------------------------------------------- item 2
@pytest.mark.parametrize("protocol", [2, 4, 5])
def test_a_raw_pickle_is_refused_as_pickled_objects(protocol, tmp_path) -> None:
    path, marker = tmp_path / "best.pt", tmp_path / "ran"
    with open(path, "wb") as f:
        pickle.dump({"weight": Payload(marker)}, f, protocol=protocol)
    with pytest.raises(CheckpointError) as error:
        load_safely(path)
    message = str(error.value)
    assert str(path) in message and "refused" in message and "pickled" in message
    assert f"protocol {protocol}" in message
    _no_advice(error.value)
    assert not marker.exists()


def test_a_torch_zip_with_a_global_is_refused_without_advice(tmp_path) -> None:
    path, marker = tmp_path / "best.pt", tmp_path / "ran"
    torch.save({"weight": Payload(marker)}, path)
    with pytest.raises(CheckpointError) as error:
        load_safely(path)
    message = str(error.value)
    assert "refused" in message and "pickled objects" in message
    assert "GLOBAL posix.mkdir" in message or "GLOBAL os.mkdir" in message
    _no_advice(error.value)
    assert not marker.exists()


def test_garbage_and_truncation_are_unreadable_not_refused(tmp_path, net) -> None:
    path = tmp_path / "x.pt"
    path.write_bytes(b"\x00garbage")
    with pytest.raises(CheckpointError, match="not a readable torch checkpoint"):
        load_safely(path)
    torch.save(net.state_dict(), path)
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(CheckpointError, match="not a readable torch checkpoint") as error:
        load_safely(path)
    _no_advice(error.value)


# --------------------------------------------------------------------------- item 3
def test_a_byte_flipped_checkpoint_is_refused_naming_it(tmp_path, net) -> None:
    run = _run(tmp_path / "run", net)
    path = run.file(BEST_FILE)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01  # inside the tensor data: the zip still parses
    path.write_bytes(bytes(data))
    changed = load_safely(path)  # what a loader without checksums would have used
    assert any(not torch.equal(changed[k], v) for k, v in net.state_dict().items())
    with pytest.raises(CheckpointError, match=r"best.pt: checksum mismatch") as error:
        load_network(run.path)
    assert str(path) in str(error.value)


def test_checksums_are_recorded_for_every_save(tmp_path, net) -> None:
    run = _run(tmp_path / "run", net)
    table = read_checksums(run.path)
    assert table["pending"] == {}
    assert table["sha256"] == {name: sha256_file(run.file(name)) for name in (BEST_FILE, LAST_FILE)}
    assert json.loads(run.config_path.read_text())["checksum_file"] == CHECKSUM_FILE
    loaded = load_network(run.path, LAST_FILE)
    assert all(torch.equal(loaded.state_dict()[k], v) for k, v in net.state_dict().items())


def test_a_save_killed_between_its_steps_still_loads(tmp_path, net, monkeypatch) -> None:
    """The digest is recorded as pending before the rename: a crash right after the
    rename (before the final checksum write) leaves a file that verifies."""
    run = _run(tmp_path / "run", net)
    calls = {"n": 0}
    real = json.dumps

    def dying(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:  # the second checksum write of the save below
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    other = {k: v + 1 for k, v in net.state_dict().items()}
    monkeypatch.setattr("mrpp_agents.runs.checkpoint.json.dumps", dying)
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint(other, run.path, BEST_FILE)
    monkeypatch.undo()
    assert read_checksums(run.path)["pending"]  # the crash left the pending digest
    state = run.load(BEST_FILE)
    assert all(torch.equal(state[k], v) for k, v in other.items())


def test_runs_without_checksums_are_handled_explicitly(tmp_path, net) -> None:
    run = _run(tmp_path / "run", net)
    unlisted = run.file("other.pt")
    torch.save(net.state_dict(), unlisted)
    with pytest.raises(CheckpointError, match="not listed in"):
        run.load("other.pt")
    run.file(CHECKSUM_FILE).unlink()
    with pytest.raises(CheckpointError, match=r"checksums.json: missing, but the run was written"):
        load_network(run.path)
    # a run directory from before checksums: no marker in config.json either
    config = json.loads(run.config_path.read_text())
    del config["checksum_file"]
    run.config_path.write_text(json.dumps(config))
    with pytest.warns(UnverifiedCheckpointWarning, match=r"python -m mrpp_agents.runs.rundir"):
        load_network(run.path)
    assert main([str(run.path)]) == 0  # the documented fix
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_network(run.path)


@pytest.mark.parametrize("name", sorted(PRETRAINED))
def test_shipped_pretrained_runs_verify(name) -> None:
    path = pretrained_path(name)
    assert read_checksums(path)["sha256"][BEST_FILE] == sha256_file(path / BEST_FILE)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_network(path)


# --------------------------------------------------------------------------- lifecycle
def test_start_refuses_a_run_and_resume_needs_one(tmp_path, net) -> None:
    run = _run(tmp_path / "run", net)
    with pytest.raises(CheckpointError, match="already holds a run"):
        run.start({"model": {}}, {})
    with pytest.raises(CheckpointError, match="nothing to resume"):
        RunDir(tmp_path / "empty").check_resumable()
    legacy = tmp_path / "legacy"
    shutil.copytree(run.path, legacy)
    (legacy / LAST_FILE).unlink()
    (legacy / "ppo_last.zip").write_bytes(b"PK")
    with pytest.raises(CheckpointError, match=r"ppo_last.zip: refused .* never read"):
        RunDir(legacy).check_resumable()


@dataclass(frozen=True)
class _Settings:
    epochs: int = 3
    lr: float = 1e-3


def test_resume_settings_tell_not_given_from_given(tmp_path) -> None:
    stored, honoured, where = _Settings(), {"epochs": "a new total"}, tmp_path / "config.json"
    assert resume_settings(stored, None, honoured, where) == (stored, {})
    assert resume_settings(stored, {"epochs": 5}, honoured, where) == (
        _Settings(epochs=5),
        {"epochs": [3, 5]},
    )
    assert resume_settings(stored, _Settings(), honoured, where) == (stored, {})
    assert resume_settings(stored, {"lr": 1e-3}, honoured, where) == (stored, {})
    with pytest.raises(ResumeError, match=r"cannot change lr \(stored 0.001, given 0.5\)"):
        resume_settings(stored, {"lr": 0.5}, honoured, where)
    with pytest.raises(ResumeError, match="cannot change lr"):
        resume_settings(stored, _Settings(epochs=5, lr=0.5), honoured, where)
    with pytest.raises(ResumeError, match=r"no field\(s\) \['momentum'\]"):
        resume_settings(stored, {"momentum": 0.9}, honoured, where)


def test_deterministic_is_restored() -> None:
    previous = torch.are_deterministic_algorithms_enabled()
    with deterministic("cpu"):
        assert torch.are_deterministic_algorithms_enabled()
    assert torch.are_deterministic_algorithms_enabled() == previous
    with pytest.raises(RuntimeError), deterministic("cpu"):
        raise RuntimeError
    assert torch.are_deterministic_algorithms_enabled() == previous


def test_a_resume_removes_the_temporaries_of_a_killed_writer(tmp_path, net) -> None:
    """A kill at a rename leaves ``.NAME.tmp-PID``; the resume (restore_views) deletes
    those of dead processes and keeps a live writer's."""
    import subprocess
    import sys

    from mrpp_agents.runs.rundir import remove_stale_temporaries

    run = _run(tmp_path / "run", net)
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    stale = run.file(f".last.pt.tmp-{dead}")
    live = run.file(f".progress.json.tmp-{os.getpid()}")
    stale.write_bytes(b"half a checkpoint")
    live.write_text("{")
    run.restore_views({})
    assert not stale.exists() and live.exists()
    assert remove_stale_temporaries(run.path) == []
