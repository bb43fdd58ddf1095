"""Resuming a fine-tuning run loads no code: crafted SB3 archives and ``last.pt`` files
are refused and run nothing."""

from __future__ import annotations

import base64
import json
import os
import pickle
import shutil
import zipfile
from pathlib import Path

import pytest
import torch
from rl_support import (
    INIT,
    _tiny,
)

from mrpp_agents.cli import main
from mrpp_agents.rl import (
    finetune,
)
from mrpp_agents.runs.checkpoint import CheckpointError, record_checksums


# --------------------------------------------------------------------------- loading runs no code
class _Payload:
    """Unpickling this creates the directory ``marker`` (proof that code ran)."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


def _sb3_archive(path: Path, marker: Path) -> None:
    """A stable-baselines3-style archive whose ``data`` holds a serialized object, as
    ``PPO.load`` deserialises (it ran code with the old resume path)."""
    blob = base64.b64encode(pickle.dumps(_Payload(marker))).decode()
    data = {"policy_class": {":type:": "<class 'type'>", ":serialized:": blob}}
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("data", json.dumps(data))
        archive.writestr("_stable_baselines3_version", "2.9.2")


def test_resume_refuses_a_malicious_archive_and_runs_nothing(e2e_run, tmp_path, capsys) -> None:
    out, marker = tmp_path / "ft", tmp_path / "code-ran"
    shutil.copytree(e2e_run[0], out)
    (out / "last.pt").unlink()
    _sb3_archive(out / "ppo_last.zip", marker)
    with pytest.raises(CheckpointError, match=r"ppo_last.zip: refused .*pickled objects"):
        finetune(INIT, out, resume=True, progress=False)
    capsys.readouterr()
    assert main(["finetune", "--init", INIT, "--out", str(out), "--resume"]) == 2
    assert "ppo_last.zip: refused" in capsys.readouterr().err
    assert not marker.exists()


def test_resume_refuses_a_malicious_last_pt_and_runs_nothing(e2e_run, tmp_path) -> None:
    out, marker = tmp_path / "ft", tmp_path / "code-ran"
    shutil.copytree(e2e_run[0], out)
    torch.save({"policy": _Payload(marker)}, out / "last.pt")
    with pytest.raises(CheckpointError, match=r"last.pt: checksum mismatch"):
        finetune(INIT, out, resume=True, progress=False)
    record_checksums(out, ["last.pt"])  # an attacker who also rewrites checksums.json
    with pytest.raises(CheckpointError, match=r"last.pt: refused — the file holds pickled"):
        finetune(INIT, out, resume=True, progress=False)
    assert not marker.exists()


# --------------------------------------------------------------------------- weights that match
def test_resume_refuses_policy_weights_of_another_dtype(e2e_run, tmp_path) -> None:
    """Checksums rewritten too: a complex64 weight in ``last.pt``'s ``"policy"`` is named."""
    out = tmp_path / "ft"
    shutil.copytree(e2e_run[0], out)
    state = torch.load(out / "last.pt", weights_only=True)
    name = next(k for k, v in state["policy"].items() if v.is_floating_point() and v.dim() == 2)
    state["policy"][name] = state["policy"][name].to(torch.complex64)
    torch.save(state, out / "last.pt")
    record_checksums(out, ["last.pt"])
    with pytest.raises(CheckpointError) as error:
        finetune(INIT, out, resume=True, progress=False)
    message = str(error.value)
    assert "last.pt ['policy']" in message and repr(name) in message, message
    assert "torch.complex64" in message and "torch.float32" in message


def test_finetune_refuses_a_bc_init_with_infinite_logits(tmp_path) -> None:
    """The BC init's ``best.pt`` (checksums rewritten): −inf on actions 0-7 is refused."""
    from mrpp_agents.policies.pretrained import pretrained_path

    init = tmp_path / "init"
    shutil.copytree(pretrained_path(INIT), init)
    state = torch.load(init / "best.pt", weights_only=True)
    state["mapper.lin2.bias"][:8] = float("-inf")
    torch.save(state, init / "best.pt")
    record_checksums(init, ["best.pt"])
    with pytest.raises(
        CheckpointError, match=r"init/best.pt: tensor 'mapper.lin2.bias'.*non-finite"
    ):
        finetune(str(init), tmp_path / "ft", _tiny(), progress=False)
    assert not (tmp_path / "ft" / "config.json").exists()
