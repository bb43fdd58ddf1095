"""What a file read from a run directory must prove before it is used.

:mod:`mrpp_agents.runs.checkpoint` reads every run file through these checks; they hold
whether or not ``checksums.json`` was rewritten along with the file (its threat model).

Bounded reads (:func:`open_regular`, :func:`read_bounded`, :func:`check_zip_bounds`)
    * Only a **regular file** is opened: a FIFO, a device (``/dev/zero``), a socket or a
      directory (also behind a symlink) is refused. The file is opened with
      ``O_NONBLOCK`` and checked with ``fstat`` on the opened descriptor, so a FIFO
      swapped in after a check cannot block the open.
    * Its size on disk is at most a limit: :data:`JSON_MAX_BYTES` for JSON files, an
      architecture-derived limit for checkpoints (:meth:`Architecture.max_bytes`), or
      :data:`MAX_CHECKPOINT_BYTES` when no architecture is known.
    * A checkpoint's zip directory is read (with :mod:`zipfile`, nothing decompressed)
      and every record's *uncompressed* size, and their total, must be within the same
      limit, so a small file whose deflated records inflate to gigabytes is refused
      before torch reads a byte of them.

Checkpoints (:func:`load_safely`)
    ``torch.load(..., weights_only=True)`` of the bounded, opened file (a raw pickle
    stream is refused unread; a refusal never repeats torch's ``weights_only=False``
    advice): tensors and plain containers only, no object rebuilt, no code run.

State dicts (:func:`check_state`, :func:`check_finite`)
    A state dict is accepted only with exactly the architecture's tensor names, and
    every tensor of the architecture's dtype and shape (strided, not meta): also the
    non-float buffers (BatchNorm's int64 ``num_batches_tracked``). Every floating
    tensor is finite (no NaN, no ±inf) and every BatchNorm ``running_var`` is >= 0.
    Each refusal is a :class:`CheckpointError` naming the file and the tensor, the
    expected and the found dtype/shape or the offending value.

What this does not prove
    That the weights are the ones a run trained: finite, well-shaped weights of the
    right dtypes can still be any numbers.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import pickle
import re
import stat
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import torch

JSON_MAX_BYTES = 16 << 20
"""Largest JSON run file read (``config.json``, ``checksums.json``, ``progress.json``,
...): 16 MiB, thousands of times what a run writes."""

LOG_MAX_BYTES = 256 << 20
"""Largest CSV run log read back on resume (``metrics.csv``, ``episodes.csv``,
``eval.csv``, ``rounds.csv``): 256 MiB, over a million episode rows."""

MAX_CHECKPOINT_BYTES = 4 << 30
"""Largest checkpoint (on disk and uncompressed) read when no architecture is known
(:func:`mrpp_agents.runs.checkpoint.load_safely` without ``max_bytes``): 4 GiB."""

BEST_FACTOR = 2
"""``best.pt`` may hold at most this many times the architecture's tensor bytes (it
holds them once; torch stores each storage whole)."""

LAST_FACTOR = 16
"""``last.pt`` may hold at most this many times the architecture's tensor bytes: the
network, Adam's two moments, and for fine-tuning the actor-critic (the network plus
its BC anchor and critic, ~3.2x) with its optimizer, ~8.5x in all."""

PICKLE_OVERHEAD_BYTES = 1 << 20
"""Added to a derived limit: the pickle record, RNG states, scheduler and logs."""

PICKLE_BYTES_PER_TENSOR = 4 << 10
"""Added to a derived limit per tensor of the architecture (each pickles in ~120 B)."""

_O_NONBLOCK = getattr(os, "O_NONBLOCK", 0)
_ZIP_MAGIC = b"PK\x03\x04"
_PICKLE_PROTO = 0x80  # the first opcode of a pickle stream of protocol >= 2


class CheckpointError(ValueError):
    """A run directory or checkpoint file cannot be used."""


# --------------------------------------------------------------------------- files
def _kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISDIR, "a directory"),
    ):
        if test(mode):
            return name
    return "not a plain file"


def open_regular(path: str | os.PathLike, max_bytes: int, what: str) -> IO[bytes]:
    """``path`` opened for binary reading, once proven a regular file of at most
    ``max_bytes`` bytes (checked on the opened descriptor; see the module docs).

    Raises:
        FileNotFoundError: no such file (callers word their own message).
        CheckpointError: naming the file — not a regular file, too large, unreadable.
    """
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | _O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise
    except OSError as error:
        raise CheckpointError(f"{path}: {what} cannot be opened ({error.strerror})") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise CheckpointError(
                f"{path}: {what} is not a regular file ({_kind(info.st_mode)}); refused "
                "without reading it"
            )
        if info.st_size > max_bytes:
            raise CheckpointError(
                f"{path}: {what} is {info.st_size} bytes, larger than the {max_bytes} bytes "
                "allowed; refused without reading it"
            )
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_bounded(path: str | os.PathLike, max_bytes: int, what: str) -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` (:func:`open_regular`; a
    file that grows while read is cut at ``max_bytes + 1`` and refused)."""
    with open_regular(path, max_bytes, what) as f:
        data = f.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise CheckpointError(f"{path}: {what} is larger than the {max_bytes} bytes allowed")
    return data


def read_json_object(path: str | os.PathLike, what: str) -> dict[str, Any]:
    """A JSON object from a regular file of at most :data:`JSON_MAX_BYTES` (plain
    ``json.loads``, no object hooks).

    Raises:
        CheckpointError: missing, not a regular file, too large, not JSON, or not an
            object; naming the file.
    """
    try:
        data = json.loads(read_bounded(path, JSON_MAX_BYTES, what))
    except FileNotFoundError as error:
        raise CheckpointError(f"{path}: no such {what}") from error
    except (OSError, ValueError) as error:
        if isinstance(error, CheckpointError):
            raise
        raise CheckpointError(f"{path}: {what} is not valid JSON ({error})") from error
    if not isinstance(data, dict):
        raise CheckpointError(f"{path}: {what} must hold a JSON object, got {type(data).__name__}")
    return data


def check_zip_bounds(f: IO[bytes], path: str | os.PathLike, max_bytes: int, why: str) -> None:
    """Refuse a zip whose records, uncompressed, exceed ``max_bytes`` (one or in total),
    reading only its directory. ``f`` is left at offset 0.

    ``why`` says where the limit comes from (it ends the message).
    """
    try:
        with zipfile.ZipFile(f) as archive:
            infos = archive.infolist()
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as error:
        raise CheckpointError(
            f"{path}: not a readable torch checkpoint (not a valid zip archive: {error})"
        ) from None
    finally:
        f.seek(0)
    total = 0
    for info in infos:
        total += info.file_size
        if info.file_size > max_bytes or total > max_bytes:
            raise CheckpointError(
                f"{path}: record {info.filename!r} is {info.file_size} bytes uncompressed "
                f"({info.compress_size} compressed; {total} bytes with the records before "
                f"it), more than the {max_bytes} bytes {why}; refused before decompressing"
            )


# --------------------------------------------------------------------------- checkpoints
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


def sha256_open(f: IO[bytes]) -> str:
    """SHA-256 of an open file from its start; ``f`` is left at offset 0."""
    digest = hashlib.sha256()
    f.seek(0)
    for block in iter(lambda: f.read(1 << 20), b""):
        digest.update(block)
    f.seek(0)
    return digest.hexdigest()


def open_checkpoint(path: Path, max_bytes: int) -> IO[bytes]:
    """:func:`open_regular` of a checkpoint; a missing file is a :class:`CheckpointError`."""
    try:
        return open_regular(path, max_bytes, "checkpoint file")
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no such checkpoint file") from None


def load_open(
    f: IO[bytes], path: Path, device: str | torch.device, max_bytes: int, why: str
) -> Any:
    """:func:`load_safely` of a file already opened by :func:`open_checkpoint` (and
    perhaps hashed from that descriptor: what was hashed is what is loaded)."""
    head = f.read(4)
    f.seek(0)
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
    check_zip_bounds(f, path, max_bytes, why)
    try:
        return torch.load(f, map_location=device, weights_only=True)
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


def load_safely(
    path: str | os.PathLike, device: str | torch.device = "cpu", max_bytes: int | None = None
) -> Any:
    """Read a torch checkpoint with tensors and plain containers only (module docs).

    This function does not check a checksum (:func:`verify_checksum` does; a run
    directory's loads go through :func:`load_checkpoint`), nor what the tensors are.

    Args:
        path: the checkpoint.
        device: ``map_location`` of its tensors.
        max_bytes: the most bytes the file may have on disk and its records
            uncompressed, one or all together (checked before anything is
            decompressed); default :data:`~mrpp_agents.runs.untrusted.MAX_CHECKPOINT_BYTES`
            (4 GiB).

    Raises:
        CheckpointError: naming the file — missing or not a regular file; larger than
            ``max_bytes`` on disk or uncompressed; a raw pickle stream (refused without
            unpickling); not a torch zip archive (truncated, corrupted or another kind
            of file); holding pickled objects other than tensors (refused, nothing
            rebuilt); or unreadable.
    """
    path = Path(path)
    limit = MAX_CHECKPOINT_BYTES if max_bytes is None else int(max_bytes)
    why = "allowed" if max_bytes is not None else "allowed for a checkpoint of unknown architecture"
    with open_checkpoint(path, limit) as f:
        return load_open(f, path, device, limit, why)


# --------------------------------------------------------------------------- state dicts
@dataclass(frozen=True)
class Architecture:
    """The tensors a state dict must hold: ``{name: (shape, dtype)}`` of a network."""

    name: str
    tensors: Mapping[str, tuple[tuple[int, ...], torch.dtype]]

    @classmethod
    def of(cls, net: torch.nn.Module) -> Architecture:
        tensors = {k: (tuple(v.shape), v.dtype) for k, v in net.state_dict().items()}
        return cls(str(getattr(net, "name", type(net).__name__)), tensors)

    @property
    def nbytes(self) -> int:
        """Bytes of the state dict's tensor data."""
        return sum(
            torch.Size(shape).numel() * torch.empty((), dtype=dtype).element_size()
            for shape, dtype in self.tensors.values()
        )

    def max_bytes(self, factor: int) -> int:
        """``factor`` x :attr:`nbytes` plus the pickle overheads (module constants)."""
        overhead = PICKLE_OVERHEAD_BYTES + PICKLE_BYTES_PER_TENSOR * len(self.tensors)
        return factor * (self.nbytes + overhead)


@functools.lru_cache(maxsize=32)
def _policy_architecture(config_json: str) -> Architecture:
    from mrpp_agents.nn import PolicyNet

    with torch.random.fork_rng(devices=[]):  # building draws initial weights
        return Architecture.of(PolicyNet.from_config(json.loads(config_json)))


def policy_architecture(model_config: Mapping[str, Any]) -> Architecture:
    """The :class:`Architecture` of ``PolicyNet.from_config(model_config)``; draws
    nothing from torch's global random generator (cached per config).

    Raises:
        KeyError, TypeError, ValueError: the config builds no network.
    """
    return _policy_architecture(json.dumps(dict(model_config), sort_keys=True))


def _first_bad(t: torch.Tensor, bad: torch.Tensor) -> str:
    count = int(bad.sum())
    index = tuple(int(i) for i in bad.nonzero()[0]) if t.dim() else ()
    return f"{count} of {t.numel()}, e.g. {t[index].item()} at index {list(index)}"


def check_finite(obj: Any, path: str | os.PathLike, where: str = "") -> None:
    """Every floating (or complex) tensor in ``obj`` (nested dicts, lists, tuples) is
    finite; the error names the tensor by its dotted key path."""
    if isinstance(obj, torch.Tensor):
        if (obj.is_floating_point() or obj.is_complex()) and not obj.is_meta:
            bad = ~torch.isfinite(obj.detach())
            if bool(bad.any()):
                raise CheckpointError(
                    f"{path}: tensor {where!r} ({obj.dtype}, shape {tuple(obj.shape)}) holds "
                    f"non-finite values (NaN or ±inf): {_first_bad(obj, bad)}; refused"
                )
    elif isinstance(obj, Mapping):
        for key, value in obj.items():
            check_finite(value, path, f"{where}.{key}" if where else str(key))
    elif isinstance(obj, (list, tuple)):
        for i, value in enumerate(obj):
            check_finite(value, path, f"{where}.{i}" if where else str(i))


def check_state(arch: Architecture, state: Any, path: str | os.PathLike) -> dict[str, torch.Tensor]:
    """``state`` proven a state dict of ``arch`` (module docs); returned as a dict.

    Raises:
        CheckpointError: naming ``path`` and the tensor — not a dict of tensors, a
            missing or unexpected name, another dtype or shape, a sparse or meta tensor,
            a non-finite value, a negative BatchNorm running variance.
    """
    mismatch = f"{path}: weights do not match the architecture {arch.name!r}"
    if not isinstance(state, Mapping):
        raise CheckpointError(f"{path}: not a state dict of tensors (a {type(state).__name__})")
    for key, value in state.items():
        if not isinstance(key, str) or not isinstance(value, torch.Tensor):
            raise CheckpointError(
                f"{path}: not a state dict of tensors (entry {key!r} is a {type(value).__name__})"
            )
    missing = sorted(set(arch.tensors) - set(state))
    unexpected = sorted(set(state) - set(arch.tensors))
    if missing or unexpected:
        raise CheckpointError(
            f"{mismatch} — missing tensors {missing[:5]}, unexpected tensors {unexpected[:5]}"
        )
    for name, (shape, dtype) in arch.tensors.items():
        t = state[name]
        if t.dtype != dtype or tuple(t.shape) != shape:
            raise CheckpointError(
                f"{mismatch} — tensor {name!r}: expected {dtype} of shape {shape}, got "
                f"{t.dtype} of shape {tuple(t.shape)}"
            )
        if t.layout != torch.strided or t.is_meta:
            raise CheckpointError(
                f"{mismatch} — tensor {name!r}: a {t.layout} {t.device.type} tensor, expected "
                "a dense tensor with data"
            )
        check_finite(t, path, name)
        if name.endswith("running_var") and bool((t < 0).any()):
            raise CheckpointError(
                f"{path}: tensor {name!r} (a BatchNorm running variance) holds negative "
                f"values: {_first_bad(t, t < 0)}; refused"
            )
    return dict(state)
