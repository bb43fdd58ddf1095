"""Run directories and checkpoints: safe to load, self-describing, resumable.

A run directory written by :func:`mrpp_agents.train.train` holds

=====================  ==============================================================
``config.json``        ``{"format": CHECKPOINT_FORMAT, "model": PolicyNet.config(),
                       "training": {...}, "data": {...}}``
``best.pt``            state dict of the network with the best validation accuracy
``last.pt``            training state for ``--resume``: network, optimizer, scheduler,
                       epoch, best accuracy, torch RNG state
``metrics.csv``        one row per epoch (train loss/accuracy, val loss/accuracy, lr)
``test_metrics.json``  accuracy of ``best.pt`` on the test split
``tensorboard/``       the same curves as TensorBoard events (when tensorboard is
                       installed)
=====================  ==============================================================

Every ``.pt`` file is read with ``torch.load(..., weights_only=True)``: tensors and
plain containers only, never pickled code. A file that is not such a checkpoint, is
truncated, or belongs to another architecture raises :class:`CheckpointError` naming
the file.
"""

from __future__ import annotations

import json
import os
import pickle
import zipfile
from pathlib import Path
from typing import Any

import torch

from mrpp_agents.nn import PolicyNet

CHECKPOINT_FORMAT = "mrpp-geognn-run-v1"
CONFIG_FILE = "config.json"
BEST_FILE = "best.pt"
LAST_FILE = "last.pt"


class CheckpointError(ValueError):
    """A run directory or checkpoint file cannot be used."""


def save_atomic(obj: Any, path: str | os.PathLike) -> None:
    """``torch.save`` to a temporary name, then rename (never a half-written file)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def write_json_atomic(data: dict[str, Any], path: str | os.PathLike) -> None:
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, path)


def load_safely(path: str | os.PathLike, device: str | torch.device = "cpu") -> Any:
    """``torch.load`` restricted to tensors and plain containers.

    Raises:
        CheckpointError: missing, truncated or not a torch file, or holding pickled
            objects other than tensors (which could run code on load).
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        return torch.load(path, map_location=device, weights_only=True)
    except pickle.UnpicklingError as error:
        if "GLOBAL" in str(error) or "global" in str(error):
            raise CheckpointError(
                f"{path}: refused — the file holds pickled objects that are not plain "
                f"tensors (loading them could execute code): {str(error).splitlines()[0]}"
            ) from error
        raise CheckpointError(
            f"{path}: not a readable torch checkpoint (corrupted?): {str(error).splitlines()[0]}"
        ) from error
    except (RuntimeError, EOFError, zipfile.BadZipFile, OSError) as error:
        raise CheckpointError(f"{path}: not a readable torch checkpoint ({error})") from error


def read_run_config(run_dir: str | os.PathLike) -> dict[str, Any]:
    """The ``config.json`` of a run directory (validated format)."""
    path = Path(run_dir) / CONFIG_FILE
    try:
        config = json.loads(path.read_text())
    except FileNotFoundError as error:
        raise CheckpointError(f"{path}: no run config (not a run directory?)") from error
    except ValueError as error:
        raise CheckpointError(f"{path}: not valid JSON ({error})") from error
    if config.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(
            f"{path}: format {config.get('format')!r}, expected {CHECKPOINT_FORMAT!r}"
        )
    return config


def load_network(
    run_dir: str | os.PathLike, which: str = BEST_FILE, device: str | torch.device = "cpu"
) -> PolicyNet:
    """Rebuild the network of a run directory and load its weights (eval mode)."""
    run_dir = Path(run_dir)
    config = read_run_config(run_dir)
    try:
        net = PolicyNet.from_config(config["model"])
    except (KeyError, TypeError, ValueError) as error:
        raise CheckpointError(f"{run_dir / CONFIG_FILE}: bad model config ({error})") from error
    state = load_safely(run_dir / which, device)
    if isinstance(state, dict) and "model" in state and which == LAST_FILE:
        state = state["model"]
    load_state(net, state, run_dir / which)
    return net.to(device).eval()


def load_state(net: torch.nn.Module, state: Any, path: str | os.PathLike) -> None:
    """``load_state_dict`` with an error naming the file when architectures differ."""
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise CheckpointError(f"{path}: not a state dict of tensors")
    try:
        net.load_state_dict(state, strict=True)
    except RuntimeError as error:
        first = str(error).splitlines()[0:3]
        raise CheckpointError(
            f"{path}: weights do not match the architecture {getattr(net, 'name', '?')!r} — "
            + " ".join(first)
        ) from error
