"""What binds a DAgger run's round folders (``OUT/data/round-k``) to the run.

Recorded
    Each round's manifest holds its plan (:func:`~mrpp_agents.dagger.collect.round_plan`):
    the run's ``seed``, env ``config`` and expert ``dataset``, and under ``"dagger"`` the
    ``round`` index, ``run_sha256`` (:func:`run_sha256`: the network, the init, the
    expert data set and every :class:`~mrpp_agents.dagger.DaggerConfig` setting a resume
    may not change), ``policy_sha256`` (the collecting weights,
    :func:`~mrpp_agents.dagger.collect.state_sha256`), and the SHA-256 of each shard.
    ``last.pt`` (``"round_files"``, :func:`round_records`) holds, per finished round, the
    SHA-256 of its ``manifest.json`` and its ``policy_sha256``.
Verified on resume (:func:`verify_round`, for every finished round)
    Every plan field equals this run's (else ``ResumeError`` naming the manifest, the
    field and both values, e.g. ``…/round-001/manifest.json: seed 1, but this run's seed
    is 0``), the manifest is complete, its SHA-256 and ``policy_sha256`` equal what
    ``last.pt`` recorded, and every shard's SHA-256 equals its manifest entry. A
    ``last.pt`` written before ``"round_files"`` existed gets the field and shard checks
    only (the manifest's and the weights' hashes were not recorded).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from mrpp_agents.dagger.config import RESUMABLE, DaggerConfig
from mrpp_agents.runs.rundir import ResumeError
from mrpp_env.datasets.shards import file_sha256
from mrpp_env.datasets.writer import MANIFEST

MANIFEST_LIMIT = 64 << 20
"""A round manifest larger than this many bytes is refused unread."""


def run_sha256(
    model: Mapping[str, Any], init: str, data: Mapping[str, Any], cfg: DaggerConfig
) -> str:
    """SHA-256 of what fixes a DAgger run's collections: ``model`` (the network's
    config), ``init``, the expert data set (``data``'s ``dataset`` and
    ``manifest_sha256``, not its folder) and ``cfg`` without :data:`RESUMABLE` fields."""
    identity = {
        "model": dict(model),
        "init": init,
        "data": {k: data[k] for k in ("dataset", "manifest_sha256")},
        "dagger": {k: v for k, v in cfg.to_json().items() if k not in RESUMABLE},
    }
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()


def round_records(folders: list[Path]) -> list[dict[str, str]]:
    """``last.pt``'s ``"round_files"``: per round folder (round 1 first), the SHA-256 of
    its manifest and the ``policy_sha256`` it records."""
    out = []
    for folder in folders:
        path = folder / MANIFEST
        out.append(
            {
                "manifest_sha256": file_sha256(path),
                "policy_sha256": str(_read_manifest(path)["dagger"]["policy_sha256"]),
            }
        )
    return out


def _read_manifest(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise ResumeError(f"{path}: missing (the round is recorded as finished in last.pt)")
    if path.stat().st_size > MANIFEST_LIMIT:
        raise ResumeError(f"{path}: {path.stat().st_size} bytes, over {MANIFEST_LIMIT}")
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        raise ResumeError(f"{path}: not a readable manifest ({error})") from error
    if not isinstance(manifest, dict) or not isinstance(manifest.get("dagger"), dict):
        raise ResumeError(f"{path}: not a DAgger round manifest (no 'dagger' object)")
    return manifest


def _differs(path: Path, label: str, found: Any, wanted: Any) -> ResumeError:
    if isinstance(found, dict) and isinstance(wanted, dict):
        key = next(k for k in sorted(set(found) | set(wanted)) if found.get(k) != wanted.get(k))
        return _differs(path, f"{label}.{key}", found.get(key), wanted.get(key))
    return ResumeError(
        f"{path}: {label} {found!r}, but this run's {label} is {wanted!r} "
        "(the folder was not collected by this run; delete it to collect the round again)"
    )


def verify_round(folder: Path, plan: Mapping[str, Any], record: Mapping[str, str] | None) -> None:
    """Check the finished round folder ``folder`` against this run (module docstring).

    Args:
        folder: ``OUT/data/round-k``.
        plan: the round's plan as this run makes it, without ``dagger.policy_sha256``.
        record: the round's entry of ``last.pt``'s ``"round_files"`` (``None``: not
            recorded, an older ``last.pt``).

    Raises:
        ResumeError: naming the file and the first field that does not match.
    """
    path = folder / MANIFEST
    manifest = _read_manifest(path)
    expected = json.loads(json.dumps(dict(plan)))
    order = ["seed", *(k for k in expected if k not in ("seed", "dagger"))]
    for key in order:
        if manifest.get(key) != expected[key]:
            raise _differs(path, key, manifest.get(key), expected[key])
    info, wanted = manifest["dagger"], expected["dagger"]
    order = ["round", "run_sha256", *(k for k in wanted if k not in ("round", "run_sha256"))]
    for key in order:
        if info.get(key) != wanted[key]:
            raise _differs(path, f"dagger.{key}", info.get(key), wanted[key])
    if record is not None and info.get("policy_sha256") != record["policy_sha256"]:
        raise _differs(path, "dagger.policy_sha256", info.get("policy_sha256"),
                       record["policy_sha256"])  # fmt: skip
    if manifest.get("complete") is not True:
        raise ResumeError(f"{path}: the round's collection is not complete")
    if record is not None and file_sha256(path) != record["manifest_sha256"]:
        raise ResumeError(
            f"{path}: SHA-256 {file_sha256(path)[:12]}…, but last.pt recorded "
            f"{record['manifest_sha256'][:12]}… for this round's manifest"
        )
    for entry in manifest.get("shards") or ():
        name = str(entry.get("file", ""))
        shard = folder / name
        if Path(name).name != name or not shard.is_file():
            raise ResumeError(f"{path}: shard entry {name!r} is not a file of {folder}")
        if file_sha256(shard) != entry.get("sha256"):
            raise ResumeError(f"{shard}: SHA-256 differs from {path}'s entry")


__all__ = ["MANIFEST_LIMIT", "round_records", "run_sha256", "verify_round"]
