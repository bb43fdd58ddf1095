"""Checkpoint files: safe to load, verified against their recorded checksums.

A run directory (its lifecycle: :class:`mrpp_agents.rundir.RunDir`) written by
:func:`mrpp_agents.train.train` holds

=====================  ==============================================================
``config.json``        ``{"format": CHECKPOINT_FORMAT, "checksum_file":
                       "checksums.json", "model": PolicyNet.config(), "training":
                       {...}, "data": {...}, "resumes": [...]}``
``best.pt``            state dict of the network with the best validation accuracy
``last.pt``            training state for ``--resume``: network (``"model"``),
                       optimizer, scheduler, epoch, best accuracy and epoch, torch
                       RNG state, and ``"views"`` (what the files below say at its
                       epoch): the commit point (:mod:`mrpp_agents.rundir`)
``checksums.json``     SHA-256 of every checkpoint (``.pt``) of the directory
``progress.json``      epochs done, the best epoch and its accuracy, and
                       ``best_sha256``: the ``best.pt`` it describes
                       (:func:`verify_described`)
``metrics.csv``        one row per epoch (train loss/accuracy, val loss/accuracy, lr)
``test_metrics.json``  accuracy of ``best.pt`` on the test split
``tensorboard/``       the same curves as TensorBoard events (when tensorboard is
                       installed)
=====================  ==============================================================

(:mod:`mrpp_agents.rl.finetune` writes the same ``config.json``, ``best.pt``,
``last.pt`` and ``checksums.json``, see there.)

Security model — every file the package reads, and how
    * ``.pt`` checkpoints: :func:`load_safely` refuses a raw pickle stream without
      unpickling it, requires torch's zip format and reads it with ``torch.load(...,
      weights_only=True)`` (tensors and plain containers only: no object is rebuilt,
      so no code runs). A refusal says that the file holds pickled objects and was not
      loaded; it never repeats torch's advice to retry with ``weights_only=False``.
    * Inside a run directory every checkpoint is first checked against the SHA-256
      recorded in ``checksums.json`` (:func:`verify_checksum`): a corrupted,
      truncated or replaced file raises :class:`CheckpointError` naming it before a
      byte of it is unpickled. The checksums catch corruption, not an attacker who can
      also rewrite ``checksums.json``; against that the tensors-only loader is the
      defence.
    * JSON files (``config.json``, ``progress.json``, ``checksums.json``, data set
      manifests) are parsed with :func:`json.loads` and no object hooks.
    * Data set shards: :mod:`mrpp_env.datasets.shards`, raw array bytes + a JSON header,
      never pickle.
    * stable-baselines3's ``.zip`` archives (``PPO.load``) unpickle the objects they
      hold; the package never reads one. Fine-tuning stores its resume state as a
      ``.pt`` (:mod:`mrpp_agents.rl.finetune`).

Run directories without ``checksums.json``
    A run written before checksums existed (its ``config.json`` has no
    ``checksum_file``) loads with an :class:`UnverifiedCheckpointWarning` naming the
    file and the command that records its checksums (``python -m
    mrpp_agents.rundir DIR``; only for files you trust). A run whose
    ``config.json`` names a checksum file that is missing, or a checkpoint the
    checksum file does not list, is refused.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import re
import warnings
import zipfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import torch

from mrpp_agents.nn import PolicyNet

CHECKPOINT_FORMAT = "mrpp-geognn-run-v1"
CHECKSUM_FORMAT = "mrpp-geognn-checksums-v1"
CONFIG_FILE = "config.json"
BEST_FILE = "best.pt"
LAST_FILE = "last.pt"
CHECKSUM_FILE = "checksums.json"
PROGRESS_FILE = "progress.json"
BEST_SHA256_KEY = "best_sha256"
"""The key of ``progress.json`` that binds ``best.pt`` (:func:`verify_described`)."""
_ZIP_MAGIC = b"PK\x03\x04"
_PICKLE_PROTO = 0x80  # the first opcode of a pickle stream of protocol >= 2


class CheckpointError(ValueError):
    """A run directory or checkpoint file cannot be used."""


class UnverifiedCheckpointWarning(UserWarning):
    """A checkpoint of a run directory without checksums was loaded unverified."""


# --------------------------------------------------------------------------- writing
def sha256_file(path: str | os.PathLike) -> str:
    """SHA-256 hex digest of a file."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _tmp(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def save_atomic(obj: Any, path: str | os.PathLike) -> None:
    """``torch.save`` to a temporary name, fsync, then rename (never a half-written
    file). Inside a run directory use :func:`save_checkpoint`, which also records the
    checksum."""
    path = Path(path)
    tmp = _tmp(path)
    with open(tmp, "wb") as f:
        torch.save(obj, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def write_text_atomic(text: str, path: str | os.PathLike) -> None:
    """``text`` to a temporary name, fsync, then rename: a reader (or a process killed
    at any point) sees the old file or the new one, never a part."""
    path = Path(path)
    tmp = _tmp(path)
    with open(tmp, "w", newline="") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def write_json_atomic(data: Mapping[str, Any], path: str | os.PathLike) -> None:
    """JSON (sorted keys, indent 1) to a temporary name, then rename."""
    write_text_atomic(json.dumps(data, indent=1, sort_keys=True) + "\n", path)


def read_json(path: str | os.PathLike, what: str = "JSON file") -> dict[str, Any]:
    """A JSON object from ``path`` (plain ``json.loads``, no object hooks).

    Raises:
        CheckpointError: missing, not JSON, or not an object; naming the file.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError as error:
        raise CheckpointError(f"{path}: no such {what}") from error
    except (OSError, ValueError) as error:
        raise CheckpointError(f"{path}: {what} is not valid JSON ({error})") from error
    if not isinstance(data, dict):
        raise CheckpointError(f"{path}: {what} must hold a JSON object, got {type(data).__name__}")
    return data


# --------------------------------------------------------------------------- checksums
def read_checksums(run_dir: str | os.PathLike) -> dict[str, Any] | None:
    """``{"sha256": {name: hex}, "pending": {name: hex}}`` of ``run_dir``, ``None`` when
    it has no checksum file."""
    path = Path(run_dir) / CHECKSUM_FILE
    if not path.exists():
        return None
    data = read_json(path, "checksum file")
    if data.get("format") != CHECKSUM_FORMAT:
        raise CheckpointError(
            f"{path}: format {data.get('format')!r}, expected {CHECKSUM_FORMAT!r}"
        )
    for key in ("sha256", "pending"):
        table = data.setdefault(key, {})
        if not isinstance(table, dict) or not all(isinstance(v, str) for v in table.values()):
            raise CheckpointError(f"{path}: {key!r} must map file names to hex digests")
    return data


def _write_checksums(run_dir: Path, data: Mapping[str, Any]) -> None:
    write_json_atomic({**data, "format": CHECKSUM_FORMAT}, run_dir / CHECKSUM_FILE)


def save_checkpoint(obj: Any, run_dir: str | os.PathLike, name: str) -> str:
    """``torch.save`` ``obj`` as ``run_dir / name`` and record its SHA-256.

    Crash-safe in every order: the new digest is recorded as *pending* before the
    file is renamed into place and becomes the recorded one afterwards, so whenever
    the process dies, the file on disk matches a recorded digest.

    Returns:
        The SHA-256 hex digest of the written file.
    """
    run_dir = Path(run_dir)
    path = run_dir / name
    tmp = _tmp(path)
    with open(tmp, "wb") as f:
        torch.save(obj, f)
        f.flush()
        os.fsync(f.fileno())
    digest = sha256_file(tmp)
    table = read_checksums(run_dir) or {"sha256": {}, "pending": {}}
    table["pending"][name] = digest
    _write_checksums(run_dir, table)
    os.replace(tmp, path)
    table["sha256"][name] = digest
    del table["pending"][name]
    _write_checksums(run_dir, table)
    return digest


def record_checksums(run_dir: str | os.PathLike, names: Iterable[str] | None = None) -> list[str]:
    """Record the SHA-256 of checkpoints already in ``run_dir`` (default: every
    ``*.pt``) and mark ``config.json`` as checksummed. For run directories written
    before checksums existed; only run it on files you trust.

    Returns:
        The names recorded.
    """
    run_dir = Path(run_dir)
    names = sorted(names) if names is not None else sorted(p.name for p in run_dir.glob("*.pt"))
    table = read_checksums(run_dir) or {"sha256": {}, "pending": {}}
    for name in names:
        if not (run_dir / name).is_file():
            raise CheckpointError(f"{run_dir / name}: no such checkpoint file")
        table["sha256"][name] = sha256_file(run_dir / name)
        table["pending"].pop(name, None)
    _write_checksums(run_dir, table)
    config_path = run_dir / CONFIG_FILE
    if config_path.exists():
        config = read_json(config_path, "run config")
        if config.get("checksum_file") != CHECKSUM_FILE:
            write_json_atomic({**config, "checksum_file": CHECKSUM_FILE}, config_path)
    return names


def verify_checksum(
    run_dir: str | os.PathLike, name: str, config: Mapping[str, Any] | None = None
) -> None:
    """Check ``run_dir / name`` against ``checksums.json`` (module docstring).

    Args:
        run_dir: the run directory.
        name: the checkpoint's file name.
        config: the run's ``config.json`` (read when not given).

    Raises:
        CheckpointError: the digest differs, the file is not listed, or the checksum
            file is missing from a run written with one.

    Warns:
        UnverifiedCheckpointWarning: a run written before checksums existed.
    """
    run_dir = Path(run_dir)
    path = run_dir / name
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    table = read_checksums(run_dir)
    if table is None:
        config = config if config is not None else read_run_config(run_dir)
        if config.get("checksum_file"):
            raise CheckpointError(
                f"{run_dir / CHECKSUM_FILE}: missing, but the run was written with checksums; "
                f"{name} cannot be verified and was not loaded"
            )
        warnings.warn(
            UnverifiedCheckpointWarning(
                f"{path}: the run directory has no {CHECKSUM_FILE} (written before "
                "checksums existed), so the file was loaded without an integrity check; "
                "if you trust its files, record their checksums with "
                f"`python -m mrpp_agents.rundir {run_dir}`"
            ),
            stacklevel=3,
        )
        return
    accepted = {table["sha256"].get(name), table["pending"].get(name)} - {None}
    if not accepted:
        raise CheckpointError(
            f"{path}: not listed in {run_dir / CHECKSUM_FILE} (not a file this run wrote); refused"
        )
    digest = sha256_file(path)
    if digest not in accepted:
        recorded = table["sha256"].get(name) or table["pending"][name]
        raise CheckpointError(
            f"{path}: checksum mismatch — SHA-256 {digest[:16]}… but {CHECKSUM_FILE} "
            f"recorded {recorded[:16]}…; the file is corrupted or was replaced, and was "
            "not loaded"
        )


# --------------------------------------------------------------------------- reading
def _refusal_detail(error: BaseException) -> str:
    """What the tensors-only unpickler objected to, without torch's retry advice."""
    text = str(error)
    found = re.search(r"GLOBAL ([\w.]+)", text)
    if found:
        return f"it references GLOBAL {found.group(1)}"
    found = re.search(r"Unsupported operand (\d+)", text)
    if found:
        return f"pickle opcode {found.group(1)} is not allowed"
    return "objects that are not tensors or plain containers"


def _first_line(error: BaseException) -> str:
    line = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
    return type(error).__name__ if "weights_only" in line else line


def load_safely(path: str | os.PathLike, device: str | torch.device = "cpu") -> Any:
    """Read a torch checkpoint with tensors and plain containers only (module docs).

    This function does not check a checksum (:func:`verify_checksum` does; a run
    directory's loads go through :func:`load_checkpoint`).

    Raises:
        CheckpointError: naming the file — missing; a raw pickle stream (refused
            without unpickling); not a torch zip archive (truncated, corrupted or
            another kind of file); holding pickled objects other than tensors (refused,
            nothing rebuilt); or unreadable.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    with open(path, "rb") as f:
        head = f.read(4)
    if head[:1] == bytes([_PICKLE_PROTO]):
        protocol = head[1] if len(head) > 1 else "?"
        raise CheckpointError(
            f"{path}: refused — the file is a raw pickle stream (protocol {protocol}) of "
            "pickled Python objects, not a torch checkpoint of tensors; it was not "
            "unpickled (unpickling it could run code)"
        )
    if head != _ZIP_MAGIC:
        raise CheckpointError(
            f"{path}: not a readable torch checkpoint (not a torch zip archive: truncated, "
            "corrupted or another kind of file)"
        )
    try:
        return torch.load(path, map_location=device, weights_only=True)
    except pickle.UnpicklingError as error:
        raise CheckpointError(
            f"{path}: refused — the file holds pickled objects other than tensors and plain "
            f"containers ({_refusal_detail(error)}); loading them could run code, so nothing "
            "was loaded"
        ) from None  # torch's message advises weights_only=False: never show it
    except (RuntimeError, EOFError, zipfile.BadZipFile, OSError, KeyError) as error:
        raise CheckpointError(
            f"{path}: not a readable torch checkpoint (corrupted?): {_first_line(error)}"
        ) from None


def read_run_config(run_dir: str | os.PathLike) -> dict[str, Any]:
    """The ``config.json`` of a run directory (validated format)."""
    path = Path(run_dir) / CONFIG_FILE
    if not path.exists():
        raise CheckpointError(f"{path}: no run config (not a run directory?)")
    config = read_json(path, "run config")
    if config.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(
            f"{path}: format {config.get('format')!r}, expected {CHECKPOINT_FORMAT!r}"
        )
    return config


def verify_described(run_dir: str | os.PathLike, name: str) -> None:
    """Refuse a ``best.pt`` that the run's ``progress.json`` does not describe.

    A run directory's ``progress.json`` names the best step and carries the SHA-256
    of the ``best.pt`` it describes (``"best_sha256"``; the write order:
    :mod:`mrpp_agents.rundir`). A run killed between writing a new ``best.pt`` and its
    record holds a checkpoint its records do not describe; it is refused until a
    resume repairs the folder. A folder without the key (older runs, the shipped
    pretrained runs) is not checked; other files are not bound.

    Raises:
        CheckpointError: naming both files and both digests.
    """
    run_dir = Path(run_dir)
    record = run_dir / PROGRESS_FILE
    if name != BEST_FILE or not record.is_file():
        return
    described = read_json(record, "progress record").get(BEST_SHA256_KEY)
    if described is None:
        return
    digest = sha256_file(run_dir / name)
    if digest != described:
        raise CheckpointError(
            f"{run_dir / name}: not the checkpoint {record} describes (SHA-256 "
            f"{digest[:16]}…, {record.name} names {str(described)[:16]}…): the run was "
            "interrupted between writing the two; resume it to repair the folder. It was "
            "not loaded"
        )


def load_checkpoint(
    run_dir: str | os.PathLike,
    name: str,
    device: str | torch.device = "cpu",
    config: Mapping[str, Any] | None = None,
) -> Any:
    """:func:`verify_checksum` and :func:`verify_described`, then :func:`load_safely`,
    of ``run_dir / name``."""
    verify_checksum(run_dir, name, config)
    verify_described(run_dir, name)
    return load_safely(Path(run_dir) / name, device)


def load_network(
    run_dir: str | os.PathLike, which: str = BEST_FILE, device: str | torch.device = "cpu"
) -> PolicyNet:
    """Rebuild the network of a run directory and load its weights (eval mode).

    ``which`` is ``best.pt`` or ``last.pt`` (whose ``"model"`` entry is the network).
    """
    run_dir = Path(run_dir)
    config = read_run_config(run_dir)
    try:
        net = PolicyNet.from_config(config["model"])
    except (KeyError, TypeError, ValueError) as error:
        raise CheckpointError(f"{run_dir / CONFIG_FILE}: bad model config ({error})") from error
    state = load_checkpoint(run_dir, which, device, config)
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
