"""Checkpoints are trusted only for what they prove, also when an attacker rewrites
``checksums.json``: names, shapes, dtypes and finiteness of every tensor, bounded
reads before decompressing, and JSON read from regular files of bounded size."""

from __future__ import annotations

import io
import os
import threading
import time
import zipfile
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from checkpoint_support import started_run  # noqa: E402

from mrpp_agents.nn import PolicyNet  # noqa: E402
from mrpp_agents.runs.checkpoint import (  # noqa: E402
    BEST_FILE,
    CHECKSUM_FILE,
    CONFIG_FILE,
    LAST_FILE,
    CheckpointError,
    load_network,
    load_safely,
    load_state,
    record_checksums,
)

CONV = "encoder.convs.0.weight"  # float32 (32, 3, 3, 3)
BIAS = "encoder.lin.bias"  # float32 (128,)
LOGITS = "mapper.lin2.bias"  # float32 (9,): the action logits' bias
RUNNING_VAR = "encoder.convs.1.running_var"  # float32 (32,)
COUNT = "encoder.convs.1.num_batches_tracked"  # int64 ()


_run = started_run


def _set(state: dict, name: str, value: torch.Tensor) -> dict:
    return {**state, name: value}


def _tamper(net: PolicyNet, name: str, how: str) -> dict:
    state = {k: v.clone() for k, v in net.state_dict().items()}
    t = state[name]
    if how == "complex64":
        return _set(state, name, t.to(torch.complex64))
    if how == "bool":
        return _set(state, name, t > 0)
    if how == "float64":
        return _set(state, name, t.double())
    if how == "int32":
        return _set(state, name, t.to(torch.int32))
    if how == "float":
        return _set(state, name, t.float())
    if how == "+inf":
        t[0] = float("inf")
    elif how == "-inf 0-7":
        t[:8] = float("-inf")
    elif how == "nan":
        t.view(-1)[5] = float("nan")
    elif how == "negative":
        t[3] = -0.5
    return state


# (tensor, tampering, words the error must hold)
CASES = [
    (CONV, "complex64", ["torch.complex64", "torch.float32", "(32, 3, 3, 3)"]),
    (BIAS, "bool", ["torch.bool", "torch.float32"]),
    (BIAS, "float64", ["torch.float64", "torch.float32"]),
    (COUNT, "int32", ["torch.int32", "torch.int64"]),
    (COUNT, "float", ["torch.float32", "torch.int64"]),
    (BIAS, "+inf", ["non-finite", "inf"]),
    (LOGITS, "-inf 0-7", ["non-finite", "8 of 9", "-inf"]),
    (CONV, "nan", ["non-finite", "nan"]),
    (RUNNING_VAR, "negative", ["negative", "-0.5"]),
]


def _ids(case) -> str:
    return f"{case[0].split('.')[-1]}-{case[1]}"


@pytest.mark.parametrize("case", CASES, ids=[_ids(c) for c in CASES])
def test_tampered_weights_with_rewritten_checksums_are_refused(case, tmp_path, net) -> None:
    name, how, words = case
    run = _run(tmp_path / "run", net)
    run.save(BEST_FILE, _tamper(net, name, how))  # an attacker who also rewrites the digest
    record_checksums(run.path)
    with pytest.raises(CheckpointError) as error:
        load_network(run.path)
    message = str(error.value)
    assert str(run.file(BEST_FILE)) in message and repr(name) in message, message
    for word in words:
        assert word in message, (word, message)


@pytest.mark.parametrize("how", ["complex64", "+inf"])
def test_last_pt_model_entry_is_checked_too(how, tmp_path, net) -> None:
    run = _run(tmp_path / "run", net)
    run.save(LAST_FILE, {"model": _tamper(net, BIAS if how == "+inf" else CONV, how)})
    with pytest.raises(CheckpointError, match=r"last.pt.*encoder\."):
        load_network(run.path, LAST_FILE)
    # the trainers' resume path: RunDir.load + load_state
    with pytest.raises(CheckpointError, match=r"last.pt.*encoder\."):
        load_state(PolicyNet.from_config(net.config()), run.load(LAST_FILE)["model"],
                   run.file(LAST_FILE))  # fmt: skip


def test_a_non_finite_optimizer_state_in_last_pt_is_refused(tmp_path, net) -> None:
    run = _run(tmp_path / "run", net)
    moment = torch.zeros(4)
    moment[1] = float("nan")
    run.save(
        LAST_FILE, {"model": net.state_dict(), "optimizer": {"state": {0: {"exp_avg": moment}}}}
    )
    with pytest.raises(CheckpointError, match=r"last.pt: tensor 'optimizer.state.0.exp_avg'.*nan"):
        run.load(LAST_FILE)


def test_the_bc_init_weights_are_checked(tmp_path, net) -> None:
    """What fine-tuning (and any caller wanting a state dict) reads as its BC init."""
    from mrpp_agents.runs.checkpoint import load_weights

    run = _run(tmp_path / "run", net)
    good = load_weights(run.path)
    assert all(torch.equal(good[k], v) for k, v in net.state_dict().items())
    run.save(BEST_FILE, _tamper(net, LOGITS, "-inf 0-7"))
    record_checksums(run.path)
    with pytest.raises(CheckpointError, match=r"best.pt: tensor 'mapper.lin2.bias'"):
        load_weights(run.path)


# --------------------------------------------------------------------------- bounds
def _inflating(path: Path, net: PolicyNet, inflate_to: int) -> None:
    """A torch checkpoint rewritten with deflated records, one of which (a tensor's
    storage) inflates to ``inflate_to`` bytes of zeros: small on disk, huge in memory."""
    buffer = io.BytesIO()
    torch.save(net.state_dict(), buffer)
    with zipfile.ZipFile(buffer) as source, zipfile.ZipFile(path, "w") as out:
        infos = source.infolist()
        biggest = max(infos, key=lambda i: i.file_size).filename
        for info in infos:
            data = source.read(info)
            if info.filename == biggest:
                data = bytes(inflate_to)
            out.writestr(info.filename, data, compress_type=zipfile.ZIP_DEFLATED)


def test_an_inflating_record_is_refused_before_decompressing(tmp_path, net, monkeypatch) -> None:
    run = _run(tmp_path / "run", net)
    _inflating(run.file(BEST_FILE), net, 64 << 20)
    record_checksums(run.path)
    assert run.file(BEST_FILE).stat().st_size < (64 << 20) // 32  # ~1000x amplification
    calls = []
    real = torch.load
    monkeypatch.setattr(torch, "load", lambda *a, **k: calls.append(a) or real(*a, **k))
    with pytest.raises(CheckpointError) as error:
        load_network(run.path)
    message = str(error.value)
    assert str(run.file(BEST_FILE)) in message and "uncompressed" in message, message
    assert "architecture" in message and not calls  # refused before torch read a record


def test_load_safely_without_an_architecture_has_a_cap(tmp_path, net) -> None:
    path = tmp_path / "x.pt"
    _inflating(path, net, 8 << 20)
    with pytest.raises(CheckpointError, match=r"x.pt: .*uncompressed"):
        load_safely(path, max_bytes=4 << 20)
    torch.save(net.state_dict(), path)
    assert set(load_safely(path)) == set(net.state_dict())  # the default cap is generous


def test_a_huge_file_is_refused_before_hashing_or_reading(tmp_path, net) -> None:
    run = _run(tmp_path / "run", net)
    with open(run.file(BEST_FILE), "r+b") as f:  # sparse: no disk space used
        f.truncate(8 << 30)
    started = time.perf_counter()
    with pytest.raises(CheckpointError, match=r"best.pt: .*bytes"):
        load_network(run.path)
    assert time.perf_counter() - started < 2


# --------------------------------------------------------------------------- JSON files
def test_a_checksum_file_that_is_dev_zero_is_refused_quickly(tmp_path, net) -> None:
    run = _run(tmp_path / "run", net)
    run.file(CHECKSUM_FILE).unlink()
    os.symlink("/dev/zero", run.file(CHECKSUM_FILE))
    started = time.perf_counter()
    with pytest.raises(CheckpointError, match=r"checksums.json: .*not a regular file"):
        load_network(run.path)
    assert time.perf_counter() - started < 2


def test_a_huge_json_file_is_refused(tmp_path, net) -> None:
    run = _run(tmp_path / "run", net)
    with open(run.file(CHECKSUM_FILE), "ab") as f:
        f.truncate(64 << 20)
    with pytest.raises(CheckpointError, match=r"checksums.json: .*larger than"):
        load_network(run.path)


def _in_thread(call, timeout: float = 10.0) -> tuple[dict, threading.Thread]:
    """Run ``call`` in a daemon thread for at most ``timeout`` s: ``{"error": what it
    raised or None}`` (empty while it still runs) and the thread."""
    outcome: dict[str, BaseException | None] = {}

    def target() -> None:
        try:
            call()
            outcome["error"] = None
        except BaseException as error:  # noqa: BLE001 - handed back to the test
            outcome["error"] = error

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(timeout)
    return outcome, thread


def test_a_fifo_config_is_refused_without_hanging(tmp_path, net) -> None:
    run = _run(tmp_path / "run", net)
    run.file(CONFIG_FILE).unlink()
    os.mkfifo(run.file(CONFIG_FILE))
    outcome, thread = _in_thread(lambda: load_network(run.path))
    if thread.is_alive():  # unblock the reader (it waits for a writer), then fail
        os.close(os.open(run.file(CONFIG_FILE), os.O_WRONLY | os.O_NONBLOCK))
        thread.join(5)
        pytest.fail("load_network hung on a FIFO config.json")
    error = outcome["error"]
    assert isinstance(error, CheckpointError), error
    assert "config.json" in str(error) and "not a regular file" in str(error)


def test_a_fifo_run_log_is_refused_on_resume_without_hanging(tmp_path) -> None:
    """A resume reads its CSV logs back to truncate them: a FIFO there is refused."""
    from mrpp_agents.runs.rundir import log_update, write_log

    log = tmp_path / "episodes.csv"
    os.mkfifo(log)
    update = log_update(["step", "value"], "step", [{"step": 1, "value": 0.5}], after=0)
    outcome, thread = _in_thread(lambda: write_log(log, update))
    if thread.is_alive():
        os.close(os.open(log, os.O_WRONLY | os.O_NONBLOCK))
        thread.join(5)
        pytest.fail("write_log hung on a FIFO run log")
    error = outcome["error"]
    assert isinstance(error, CheckpointError), error
    assert "episodes.csv" in str(error) and "not a regular file" in str(error)
