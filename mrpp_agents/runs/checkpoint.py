"""Checkpoint files: safe to load, verified against their recorded checksums.

A run directory (its lifecycle: :class:`mrpp_agents.runs.rundir.RunDir`) written by
:func:`mrpp_agents.bc.train.train` holds

=====================  ==============================================================
``config.json``        ``{"format": CHECKPOINT_FORMAT, "checksum_file":
                       "checksums.json", "model": PolicyNet.config(), "training":
                       {...}, "data": {...}, "resumes": [...]}``
``best.pt``            state dict of the network with the best validation accuracy
``last.pt``            training state for ``--resume``: network (``"model"``),
                       optimizer, scheduler, epoch, best accuracy and epoch, torch
                       RNG state, and ``"views"`` (what the files below say at its
                       epoch): the commit point (:mod:`mrpp_agents.runs.rundir`)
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
    * Inside a run directory every checkpoint is opened once (a regular file only) and
      checked against the SHA-256 recorded in ``checksums.json`` (:func:`verify_checksum`)
      from that open descriptor: a corrupted, truncated or replaced file raises
      :class:`CheckpointError` naming it before a byte of it is unpickled.
    * The checksums catch corruption, not an attacker who can also rewrite
      ``checksums.json``. Against that attacker, whatever the checksums say
      (:mod:`mrpp_agents.runs.untrusted`):

      - **bounded reads**: before anything is decompressed, the file's size on disk
        and each zip record's uncompressed size (and their total) must be within a
        limit derived from the run's architecture (:func:`checkpoint_limit`: 2x the
        network's tensor bytes for ``best.pt``, 16x for ``last.pt``, plus pickle
        overheads; 4 GiB when no architecture is known), so a small file that inflates
        to gigabytes is refused with next to no memory used;
      - **weights that match**: every load of weights into a network
        (:func:`load_network`, :func:`load_weights`, :func:`load_state`: the evaluation,
        export, resume of every trainer, the BC init of fine-tuning and DAgger, the
        frozen heads' encoder) accepts exactly the architecture's tensor names, each of
        the architecture's dtype and shape (non-float buffers included), every floating
        tensor finite and every BatchNorm ``running_var`` >= 0;
      - every floating tensor anywhere in a loaded checkpoint (optimizer moments of
        ``last.pt`` included) is finite (:func:`load_checkpoint`);
      - each refusal is a :class:`CheckpointError` naming the file and the tensor.

      Still **not** guaranteed: that the weights are the run's. Finite, well-shaped
      weights of the right dtypes can be any numbers (a policy that acts badly), and an
      optimizer state of the right kind can hold any finite moments. Only the checksums,
      kept where the attacker cannot write, bind the files to the run.
    * JSON files (``config.json``, ``progress.json``, ``checksums.json``, other run
      JSON via :func:`read_json`) are read only from regular files (a FIFO or
      ``/dev/zero`` is refused without blocking or reading) of at most
      :data:`~mrpp_agents.runs.untrusted.JSON_MAX_BYTES` (16 MiB), and parsed with
      :func:`json.loads` and no object hooks. Data set manifests
      (:mod:`mrpp_env.datasets`) are parsed with :func:`json.loads` and no object hooks
      too, but not size-capped.
    * Data set shards: :mod:`mrpp_env.datasets.shards`, raw array bytes + a JSON header,
      never pickle.
    * stable-baselines3's ``.zip`` archives (``PPO.load``) unpickle the objects they
      hold; the package never reads one. Fine-tuning stores its resume state as a
      ``.pt`` (:mod:`mrpp_agents.rl.finetune`).

Run directories without ``checksums.json``
    A run written before checksums existed (its ``config.json`` has no
    ``checksum_file``) loads with an :class:`UnverifiedCheckpointWarning` naming the
    file and the command that records its checksums (``python -m
    mrpp_agents.runs.rundir DIR``; only for files you trust). A run whose
    ``config.json`` names a checksum file that is missing, or a checkpoint the
    checksum file does not list, is refused.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import torch

from mrpp_agents.nn import PolicyNet
from mrpp_agents.runs.untrusted import (
    BEST_FACTOR,
    LAST_FACTOR,
    MAX_CHECKPOINT_BYTES,
    Architecture,
    CheckpointError,
    check_finite,
    check_state,
    load_open,
    open_checkpoint,
    policy_architecture,
    read_json_object,
    sha256_open,
)
from mrpp_agents.runs.untrusted import (
    load_safely as load_safely,  # re-exported: the public reader of one file
)

CHECKPOINT_FORMAT = "mrpp-geognn-run-v1"
CHECKSUM_FORMAT = "mrpp-geognn-checksums-v1"
CONFIG_FILE = "config.json"
BEST_FILE = "best.pt"
LAST_FILE = "last.pt"
CHECKSUM_FILE = "checksums.json"
PROGRESS_FILE = "progress.json"
BEST_SHA256_KEY = "best_sha256"
"""The key of ``progress.json`` that binds ``best.pt`` (:func:`verify_described`)."""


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
    """A JSON object from ``path`` (plain ``json.loads``, no object hooks), read only
    from a regular file of at most :data:`JSON_MAX_BYTES` (16 MiB).

    Raises:
        CheckpointError: missing, not a regular file (a FIFO, ``/dev/zero``, ...), too
            large, not JSON, or not an object; naming the file.
    """
    return read_json_object(path, what)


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
    run_dir: str | os.PathLike,
    name: str,
    config: Mapping[str, Any] | None = None,
    digest: str | None = None,
) -> None:
    """Check ``run_dir / name`` against ``checksums.json`` (module docstring).

    Args:
        run_dir: the run directory.
        name: the checkpoint's file name.
        config: the run's ``config.json`` (read when not given).
        digest: the file's SHA-256 when the caller hashed it (from the descriptor it
            then loads); else the file is hashed here (a regular file of at most
            :data:`~mrpp_agents.runs.untrusted.MAX_CHECKPOINT_BYTES`).

    Raises:
        CheckpointError: the digest differs, the file is not listed, or the checksum
            file is missing from a run written with one.

    Warns:
        UnverifiedCheckpointWarning: a run written before checksums existed.
    """
    run_dir = Path(run_dir)
    path = run_dir / name
    if digest is None:
        with open_checkpoint(path, MAX_CHECKPOINT_BYTES) as f:
            digest = sha256_open(f)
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
                f"`python -m mrpp_agents.runs.rundir {run_dir}`"
            ),
            stacklevel=3,
        )
        return
    accepted = {table["sha256"].get(name), table["pending"].get(name)} - {None}
    if not accepted:
        raise CheckpointError(
            f"{path}: not listed in {run_dir / CHECKSUM_FILE} (not a file this run wrote); refused"
        )
    if digest not in accepted:
        recorded = table["sha256"].get(name) or table["pending"][name]
        raise CheckpointError(
            f"{path}: checksum mismatch — SHA-256 {digest[:16]}… but {CHECKSUM_FILE} "
            f"recorded {recorded[:16]}…; the file is corrupted or was replaced, and was "
            "not loaded"
        )


# --------------------------------------------------------------------------- reading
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


def checkpoint_limit(config: Mapping[str, Any], name: str) -> tuple[int, str]:
    """The most bytes ``name`` of a run with ``config`` may hold (on disk and
    uncompressed), and where that number comes from.

    ``best.pt``: :data:`~mrpp_agents.runs.untrusted.BEST_FACTOR` (2) x the tensor bytes of
    ``config["model"]`` + pickle overheads; ``last.pt`` and any other name:
    :data:`~mrpp_agents.runs.untrusted.LAST_FACTOR` (16) x; a config that builds no network:
    :data:`~mrpp_agents.runs.untrusted.MAX_CHECKPOINT_BYTES`.
    """
    try:
        arch = policy_architecture(config["model"])
    except (KeyError, TypeError, ValueError):
        return MAX_CHECKPOINT_BYTES, "allowed for a checkpoint of unknown architecture"
    factor = BEST_FACTOR if name == BEST_FILE else LAST_FACTOR
    return arch.max_bytes(factor), (
        f"allowed for a {name} of the architecture {arch.name!r} ({factor} x its "
        f"{arch.nbytes} tensor bytes + overheads)"
    )


def verify_described(run_dir: str | os.PathLike, name: str, digest: str | None = None) -> None:
    """Refuse a ``best.pt`` that the run's ``progress.json`` does not describe.

    A run directory's ``progress.json`` names the best step and carries the SHA-256
    of the ``best.pt`` it describes (``"best_sha256"``; the write order:
    :mod:`mrpp_agents.runs.rundir`). A run killed between writing a new ``best.pt`` and its
    record holds a checkpoint its records do not describe; it is refused until a
    resume repairs the folder. That includes a run killed right after its *first*
    ``best.pt``: its ``progress.json`` was written before any ``best.pt`` existed
    and says so (``"best_sha256": null``). A folder without the key (older runs, the
    shipped pretrained runs) is not checked; other files are not bound. ``digest``:
    the file's SHA-256 when the caller hashed it (:func:`load_checkpoint` does).

    Raises:
        CheckpointError: naming both files and both digests.
    """
    run_dir = Path(run_dir)
    record = run_dir / PROGRESS_FILE
    if name != BEST_FILE or not record.is_file():
        return
    progress = read_json(record, "progress record")
    if BEST_SHA256_KEY not in progress:
        return
    described = progress[BEST_SHA256_KEY]
    if described is None:
        raise CheckpointError(
            f"{run_dir / name}: {record} records no best checkpoint yet ({BEST_SHA256_KEY} "
            f"null): the run was interrupted between writing the two; resume it to repair "
            "the folder. It was not loaded"
        )
    digest = digest if digest is not None else sha256_file(run_dir / name)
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
    max_bytes: int | None = None,
) -> Any:
    """``run_dir / name`` opened once, bounded, checked by :func:`verify_checksum` and
    :func:`verify_described` from that descriptor, read tensors only, every floating
    tensor in it finite.

    Args:
        run_dir: the run directory.
        name: the checkpoint's file name.
        device: ``map_location`` of its tensors.
        config: the run's ``config.json`` (read when not given).
        max_bytes: the most bytes the file may hold (:func:`load_safely`); default
            :func:`checkpoint_limit`, derived from the run's architecture.

    Raises:
        CheckpointError: as :func:`verify_checksum`, :func:`verify_described` and
            :func:`load_safely`, or a
            non-finite tensor (named by its key path, e.g. ``optimizer.state.0.exp_avg``).
    """
    run_dir = Path(run_dir)
    path = run_dir / name
    config = config if config is not None else read_run_config(run_dir)
    if max_bytes is None:
        max_bytes, why = checkpoint_limit(config, name)
    else:
        why = "allowed"
    with open_checkpoint(path, max_bytes) as f:
        digest = sha256_open(f)
        verify_checksum(run_dir, name, config, digest=digest)
        verify_described(run_dir, name, digest)
        obj = load_open(f, path, device, max_bytes, why)
    check_finite(obj, path)
    return obj


def _model_state(state: Any, which: str) -> Any:
    """The network's state dict of a loaded ``best.pt`` or ``last.pt``."""
    if isinstance(state, dict) and "model" in state and which == LAST_FILE:
        return state["model"]
    return state


def load_weights(
    run_dir: str | os.PathLike, which: str = BEST_FILE, device: str | torch.device = "cpu"
) -> dict[str, torch.Tensor]:
    """The network weights of a run directory as a state dict, proven to match the
    architecture of its ``config.json`` (:func:`mrpp_agents.runs.untrusted.check_state`),
    without building the network in the caller's random stream.

    ``which`` is ``best.pt`` or ``last.pt`` (its ``"model"`` entry).
    """
    run_dir = Path(run_dir)
    config = read_run_config(run_dir)
    try:
        arch = policy_architecture(config["model"])
    except (KeyError, TypeError, ValueError) as error:
        raise CheckpointError(f"{run_dir / CONFIG_FILE}: bad model config ({error})") from error
    max_bytes = arch.max_bytes(BEST_FACTOR if which == BEST_FILE else LAST_FACTOR)
    state = load_checkpoint(run_dir, which, device, config, max_bytes)
    return check_state(arch, _model_state(state, which), run_dir / which)


def load_network(
    run_dir: str | os.PathLike, which: str = BEST_FILE, device: str | torch.device = "cpu"
) -> PolicyNet:
    """Rebuild the network of a run directory and load its weights (eval mode),
    checked as :func:`load_state` checks them.

    ``which`` is ``best.pt`` or ``last.pt`` (whose ``"model"`` entry is the network).
    """
    run_dir = Path(run_dir)
    config = read_run_config(run_dir)
    try:
        net = PolicyNet.from_config(config["model"])
    except (KeyError, TypeError, ValueError) as error:
        raise CheckpointError(f"{run_dir / CONFIG_FILE}: bad model config ({error})") from error
    state = load_checkpoint(run_dir, which, device, config)
    load_state(net, _model_state(state, which), run_dir / which)
    return net.to(device).eval()


def load_state(net: torch.nn.Module, state: Any, path: str | os.PathLike) -> None:
    """``load_state_dict`` of a state dict proven to match ``net``: the same tensor
    names, dtypes and shapes, finite, BatchNorm variances >= 0
    (:func:`mrpp_agents.runs.untrusted.check_state`).

    Raises:
        CheckpointError: naming ``path`` and the first tensor that does not match.
    """
    state = check_state(Architecture.of(net), state, path)
    try:
        net.load_state_dict(state, strict=True)
    except RuntimeError as error:
        first = str(error).splitlines()[0:3]
        raise CheckpointError(
            f"{path}: weights do not match the architecture {getattr(net, 'name', '?')!r} — "
            + " ".join(first)
        ) from error
