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
)

from mrpp_agents.checkpoint import CheckpointError, record_checksums
from mrpp_agents.cli import main
from mrpp_agents.rl import (
    finetune,
)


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
