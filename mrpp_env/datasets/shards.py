"""Self-validating, deterministic shard files of named numpy arrays.

Layout of one ``.shard`` file (all integers little-endian)::

    magic     8 bytes  b"MRPPSHRD"
    version   uint32   FORMAT_VERSION
    hlen      uint64   length of the header
    header    hlen bytes of UTF-8 JSON (sorted keys): {"arrays": [{name, dtype, shape}],
              "meta": {...}, "payload_bytes": int, "payload_sha256": hex}
    payload   zlib (level 6) of the arrays' bytes, each byte-shuffled (byte plane k of
              every element together, as Blosc's shuffle), in header order

Byte shuffling groups the slowly varying high bytes of float32 lidar ranges, which
roughly halves their compressed size. Nothing in a file depends on time, host or
process, so the same arrays and meta give byte-identical files. Files are written to a
temporary name in the same folder, fsync'ed, then atomically renamed: a killed writer
never leaves a half-written shard under the final name.

Every read checks magic, version, header, payload length (truncation) and SHA-256
(corruption) and raises :class:`ShardError` naming the file.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np

MAGIC = b"MRPPSHRD"
FORMAT_VERSION = 2
"""Version 2 (this release) adds each robot's 9 action costs (``costs``) to every
snapshot; version 1 shards lack them and are refused with the fix (regenerate)."""
REGENERATE_HINT = (
    "regenerate the data set into a new folder with `mrpp generate` (format 2 stores each "
    "robot's 9 action costs, for tie-aware accuracy and regret)"
)
_PREFIX = struct.Struct("<8sIQ")


class ShardError(ValueError):
    """A shard (or manifest) is truncated, corrupted, or of another format version."""


def _shuffle(array: np.ndarray) -> bytes:
    flat = np.ascontiguousarray(array).reshape(-1)
    size = flat.dtype.itemsize
    if size == 1:
        return flat.tobytes()
    return flat.view(np.uint8).reshape(-1, size).T.tobytes()


def _unshuffle(raw: bytes, dtype: np.dtype, shape: tuple[int, ...]) -> np.ndarray:
    size = dtype.itemsize
    planes = np.frombuffer(raw, dtype=np.uint8)
    if size > 1:
        planes = planes.reshape(size, -1).T
    return np.ascontiguousarray(planes).view(dtype).reshape(shape)


def write_shard(path: str | os.PathLike, arrays: dict[str, np.ndarray], meta: dict) -> int:
    """Write ``arrays`` (name → array) and JSON-able ``meta`` atomically to ``path``.

    Returns:
        The file size in bytes.
    """
    path = Path(path)
    specs, chunks = [], []
    for name, array in arrays.items():
        array = np.asarray(array)
        if array.dtype.hasobject:
            raise ValueError(f"shard array {name!r} has object dtype")
        specs.append({"name": name, "dtype": array.dtype.str, "shape": list(array.shape)})
        chunks.append(_shuffle(array))
    payload = zlib.compress(b"".join(chunks), 6)
    header = json.dumps(
        {
            "arrays": specs,
            "meta": meta,
            "payload_bytes": len(payload),
            "payload_sha256": hashlib.sha256(payload).hexdigest(),
        },
        sort_keys=True,
        separators=(",", ":"),
    ).encode()
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(_PREFIX.pack(MAGIC, FORMAT_VERSION, len(header)))
        f.write(header)
        f.write(payload)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path.stat().st_size


def read_shard_header(path: str | os.PathLike) -> dict[str, Any]:
    """The JSON header of a shard (checks magic and version, not the payload)."""
    header, _ = _read(Path(path), payload=False)
    return header


def read_shard(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read and fully validate a shard.

    Returns:
        ``(arrays, meta)``.

    Raises:
        ShardError: naming the file, for a missing, truncated, corrupted or
            wrong-version shard.
    """
    path = Path(path)
    header, payload = _read(path, payload=True)
    try:
        raw = zlib.decompress(payload)
    except zlib.error as error:
        raise ShardError(f"{path}: payload does not decompress ({error})") from error
    arrays, offset = {}, 0
    for spec in header["arrays"]:
        dtype = np.dtype(spec["dtype"])
        shape = tuple(spec["shape"])
        nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        if offset + nbytes > len(raw):
            raise ShardError(f"{path}: array {spec['name']!r} runs past the payload")
        arrays[spec["name"]] = _unshuffle(raw[offset : offset + nbytes], dtype, shape)
        offset += nbytes
    if offset != len(raw):
        raise ShardError(f"{path}: {len(raw) - offset} unexpected bytes after the arrays")
    return arrays, header["meta"]


def _read(path: Path, payload: bool) -> tuple[dict[str, Any], bytes]:
    try:
        with open(path, "rb") as f:
            prefix = f.read(_PREFIX.size)
            if len(prefix) < _PREFIX.size:
                raise ShardError(f"{path}: truncated ({len(prefix)} bytes, no header)")
            magic, version, hlen = _PREFIX.unpack(prefix)
            if magic != MAGIC:
                raise ShardError(f"{path}: not an mrpp shard (magic {magic!r})")
            if version != FORMAT_VERSION:
                raise ShardError(
                    f"{path}: shard format version {version}, this package reads version "
                    f"{FORMAT_VERSION}; {REGENERATE_HINT}"
                )
            raw_header = f.read(hlen)
            if len(raw_header) < hlen:
                raise ShardError(f"{path}: truncated inside the header")
            try:
                header = json.loads(raw_header)
            except ValueError as error:
                raise ShardError(f"{path}: header is not valid JSON ({error})") from error
            if not payload:
                return header, b""
            body = f.read()
    except OSError as error:
        raise ShardError(f"{path}: cannot read shard ({error})") from error
    if len(body) != header["payload_bytes"]:
        raise ShardError(
            f"{path}: truncated or padded payload ({len(body)} bytes, header says "
            f"{header['payload_bytes']})"
        )
    if hashlib.sha256(body).hexdigest() != header["payload_sha256"]:
        raise ShardError(f"{path}: checksum mismatch (corrupted payload)")
    return header, body


def file_sha256(path: str | os.PathLike) -> str:
    """SHA-256 hex digest of a whole file (what the manifest records)."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
