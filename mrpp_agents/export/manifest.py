"""An export folder's ``manifest.json``: its layout, and the checks that run before any
stage file of the folder reaches onnxruntime.

Layout (:data:`FORMAT` 2)::

    format    2
    model     PolicyNet.config() of the exported network (name, hops, features,
              map_size, n_actions, r_com, in_channels when not 3, layer options)
    stages    {"encode": FILE, "hops": [{"send": FILE, "receive": FILE,
               "message_channels": M}, ...], "decide": FILE}; one hop entry per
              model.hops (none for "cnn")
    sha256    {FILE: hex SHA-256} of exactly the stage files
    source    {"policy", "run_dir", "checkpoint", "checkpoint_sha256",
               "config_sha256"}: what was exported (run directory, its checkpoint
              file and the SHA-256 of it and of its config.json); null for a network
              exported from memory (mrpp_agents.export.export_network)
    check     {"max_abs_diff", "error", "robots", "atol"}: the export's own check
    opset, torch, inputs   informational

Guarantees (:func:`read_manifest`, :func:`read_stage`): the manifest is a regular file
of at most :data:`MAX_MANIFEST_BYTES` holding that layout with every key present and
typed; its hop list agrees with ``model.hops``; every stage is a relative path that
resolves (symlinks followed) inside the folder, and all are distinct; its recorded check
passed (``error <= atol``); a stage's bytes are read once, at most
:data:`MAX_STAGE_BYTES`, and handed on only if their SHA-256 is the manifest's. Each
refusal is an :class:`ExportError` naming the file and the field.

Threat model: the digests catch a stage changed or replaced after the export (flipped
bytes, another export's file copied in) and a manifest edited without its stages
following. A manifest rewritten together with its stages is self-consistent: what binds
it to a trained network is ``source.checkpoint_sha256``, which can be compared with the
run directory's ``checksums.json``.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from pathlib import Path
from typing import Any

from mrpp_agents.nn import NETWORKS

MANIFEST = "manifest.json"
FORMAT = 2
"""Version of :data:`MANIFEST`'s layout (1: no digests, no source; refused)."""

MAX_MANIFEST_BYTES = 1 << 20
MAX_STAGE_BYTES = 1 << 30
_HEX = re.compile(r"[0-9a-f]{64}")


class ExportError(ValueError):
    """An export failed its check, or an export folder cannot be used (the message names
    the file and the field)."""


def _kind(value: Any, kind: str) -> bool:
    if kind == "int":
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == "number":
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind == "hex":
        return isinstance(value, str) and _HEX.fullmatch(value) is not None
    if kind.endswith("|null"):
        return value is None or _kind(value, kind[: -len("|null")])
    return isinstance(value, {"str": str, "object": dict, "list": list}[kind])


_WORDS = {
    "int": "an integer",
    "number": "a number",
    "hex": "a 64-digit lowercase hex SHA-256",
    "str": "a string",
    "object": "a JSON object",
    "list": "a list",
}


def _field(path: Path, data: dict, key: str, kind: str, where: str = "") -> Any:
    """``data[key]`` if present and of ``kind``, else an error naming ``where + key``."""
    if key not in data:
        raise ExportError(f"{path}: {where}{key} is missing")
    value = data[key]
    if not _kind(value, kind):
        words = _WORDS[kind.removesuffix("|null")] + (" or null" if "|null" in kind else "")
        raise ExportError(f"{path}: {where}{key} must be {words}, got {value!r:.80}")
    return value


def stage_path(folder: Path, name: str, field: str) -> Path:
    """``folder / name`` if ``name`` is relative and stays inside ``folder``.

    Raises:
        ExportError: absolute, empty, or resolving outside the folder.
    """
    manifest = folder / MANIFEST
    if not name or Path(name).is_absolute():
        raise ExportError(
            f"{manifest}: {field} must be a file name inside the folder, got {name!r}"
        )
    path = folder / name
    if not path.resolve().is_relative_to(folder.resolve()):
        raise ExportError(f"{manifest}: {field} {name!r} points outside the folder {folder}")
    return path


def stage_fields(path: Path, stages: dict, hops: int) -> dict[str, str]:
    """``{field: file}`` of every entry of a manifest's ``stages`` (e.g.
    ``"stages.hops[0].send": "hop0_send.onnx"``), in run order, typed and counted;
    ``path`` is the manifest (for the messages).

    Raises:
        ExportError: a missing or mistyped entry, or not ``hops`` hop entries.
    """
    found = {"stages.encode": _field(path, stages, "encode", "str", "stages.")}
    listed = _field(path, stages, "hops", "list", "stages.")
    if len(listed) != hops:
        raise ExportError(
            f"{path}: stages.hops lists {len(listed)} hop(s), but model.hops is {hops}"
        )
    for i, hop in enumerate(listed):
        where = f"stages.hops[{i}]."
        if not isinstance(hop, dict):
            raise ExportError(f"{path}: stages.hops[{i}] must be a JSON object, got {hop!r:.80}")
        found[where + "send"] = _field(path, hop, "send", "str", where)
        found[where + "receive"] = _field(path, hop, "receive", "str", where)
        if _field(path, hop, "message_channels", "int", where) < 1:
            raise ExportError(f"{path}: {where}message_channels must be >= 1")
    found["stages.decide"] = _field(path, stages, "decide", "str", "stages.")
    return found


def read_manifest(folder: Path, checked: bool = True) -> dict[str, Any]:
    """The validated manifest of ``folder`` (module docstring, *Guarantees*).

    ``checked=False`` skips only the recorded check (``check`` may be absent): the
    exporter reads the folder it is still checking that way.

    Raises:
        ExportError: naming the file and the field.
    """
    path = folder / MANIFEST
    if not path.is_file():
        raise ExportError(f"{path}: no export manifest (not a folder written by mrpp export?)")
    if path.stat().st_size > MAX_MANIFEST_BYTES:
        raise ExportError(f"{path}: larger than {MAX_MANIFEST_BYTES} bytes, not a manifest")
    try:
        data = json.loads(path.read_bytes())
    except (OSError, ValueError) as error:
        raise ExportError(f"{path}: not valid JSON ({error})") from error
    if not isinstance(data, dict):
        raise ExportError(f"{path}: must hold a JSON object, got {type(data).__name__}")
    version = _field(path, data, "format", "int")
    if version != FORMAT:
        raise ExportError(
            f"{path}: format {version}, expected {FORMAT} (an older export has no "
            "digests: export it again with mrpp export)"
        )
    model = _field(path, data, "model", "object")
    if _field(path, model, "name", "str", "model.") not in NETWORKS:
        raise ExportError(f"{path}: model.name must be one of {NETWORKS}, got {model['name']!r}")
    for key in ("hops", "features", "map_size", "n_actions"):
        if _field(path, model, key, "int", "model.") < (0 if key == "hops" else 1):
            raise ExportError(f"{path}: model.{key} must be positive, got {model[key]}")
    if "in_channels" in model and _field(path, model, "in_channels", "int", "model.") < 1:
        raise ExportError(f"{path}: model.in_channels must be positive, got {model['in_channels']}")
    stages = stage_fields(path, _field(path, data, "stages", "object"), model["hops"])
    seen: dict[str, str] = {}
    for field, name in stages.items():
        stage_path(folder, name, field)
        if name in seen:
            raise ExportError(
                f"{path}: {field} {name!r} is also {seen[name]}: each stage has its own file"
            )
        seen[name] = field
    digests = _field(path, data, "sha256", "object")
    for field, name in stages.items():
        if name not in digests:
            raise ExportError(f"{path}: sha256 has no digest of {name!r} ({field})")
        _field(path, digests, name, "hex", "sha256.")
    for name in sorted(set(digests) - set(seen)):
        raise ExportError(f"{path}: sha256 lists {name!r}, which is no stage")
    source = _field(path, data, "source", "object")
    for key in ("policy", "run_dir", "checkpoint"):
        _field(path, source, key, "str|null", "source.")
    for key in ("checkpoint_sha256", "config_sha256"):
        _field(path, source, key, "hex|null", "source.")
    for key, kind in (("opset", "int"), ("torch", "str"), ("inputs", "object")):
        _field(path, data, key, kind)
    if checked:
        check = _field(path, data, "check", "object")
        error = _field(path, check, "error", "number", "check.")
        atol = _field(path, check, "atol", "number", "check.")
        _field(path, check, "max_abs_diff", "number", "check.")
        _field(path, check, "robots", "int", "check.")
        if not (math.isfinite(atol) and atol >= 0 and error <= atol):
            raise ExportError(
                f"{path}: check.error {error} > check.atol {atol}: this export failed its check"
            )
    return data


def read_stage(folder: Path, manifest: dict[str, Any], name: str, field: str) -> bytes:
    """The bytes of stage ``name`` (the manifest's ``field``), verified against the
    manifest's ``sha256[name]``; read once, so what is verified is what runs.

    Raises:
        ExportError: missing, not a regular file, too large, or another digest.
    """
    path = stage_path(folder, name, field)
    if not path.exists():
        raise ExportError(f"{path}: no such stage file ({MANIFEST} {field})")
    if not path.is_file():
        raise ExportError(f"{path}: not a regular file ({MANIFEST} {field})")
    if path.stat().st_size > MAX_STAGE_BYTES:
        raise ExportError(f"{path}: larger than {MAX_STAGE_BYTES} bytes ({MANIFEST} {field})")
    data = path.read_bytes()
    digest, want = hashlib.sha256(data).hexdigest(), manifest["sha256"][name]
    if digest != want:
        raise ExportError(
            f"{path}: SHA-256 {digest[:16]}… is not {MANIFEST} sha256[{name!r}] "
            f"{want[:16]}… ({field}): the file was changed or replaced after the export"
        )
    return data


def write_manifest(folder: Path, manifest: dict[str, Any]) -> None:
    """``manifest`` as ``folder / manifest.json`` (indented JSON, no NaN)."""
    (folder / MANIFEST).write_text(json.dumps(manifest, indent=2, allow_nan=False) + "\n")
