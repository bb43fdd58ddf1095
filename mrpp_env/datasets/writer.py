"""Writing a data set folder: its shards and its manifest's lifecycle.

* :func:`write_snapshot_shard` — the records of consecutive worlds as one shard file
  (:mod:`mrpp_env.datasets.shards`) and its manifest entry (with :func:`shard_stats`);
  :func:`reuse_shard` — the entry of a valid shard already on disk (resume).
* :func:`open_dataset_folder` / :func:`finish_manifest` — the manifest written first
  with ``"complete": false`` (refusing a folder of another data set, or shards without
  a manifest) and rewritten complete at the end (:mod:`mrpp_env.datasets.generate`,
  "Storage").

Used by :func:`mrpp_env.datasets.generate_dataset` and by ``mrpp_agents.dagger``'s
collection (the same format for the states its policies visit).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mrpp_env.config import EnvConfig
from mrpp_env.datasets.shards import ShardError, file_sha256, read_shard, write_shard

SPLITS: tuple[str, ...] = ("train", "test", "val")
"""The splits of every data set, in manifest order."""
MANIFEST = "manifest.json"
"""The file name of a data set folder's manifest."""


def write_snapshot_shard(
    path: str | os.PathLike,
    config: EnvConfig,
    split: str,
    index: int,
    worlds: Sequence[tuple[int, np.ndarray, list[dict[str, np.ndarray]]]],
    meta: dict[str, Any],
) -> dict[str, Any]:
    """Write the snapshots of consecutive worlds as one shard (atomically) and return
    its manifest entry.

    Args:
        path: the shard file (``{split}-{index:05d}.shard`` in the data set folder).
        config: the data set's env config (for the statistics).
        split, index: where the shard belongs (recorded in the entry).
        worlds: per world, in order, ``(world id, obstacles (M, 5), records)`` with the
            :func:`team_record` s of its snapshots (at least one in all; every world
            must have the same M).
        meta: the shard header's JSON ``meta`` (what a resume compares, see
            :func:`reuse_shard`).

    Returns:
        ``{"file", "split", "index", "worlds", "snapshots", "bytes", "sha256",
        "stats"}`` (``stats``: :func:`shard_stats`, dropped from the manifest by
        :func:`finish_manifest`).
    """
    path = Path(path)
    world_of, records = [], []
    for row, (_, _, recs) in enumerate(worlds):
        world_of += [row] * len(recs)
        records += recs
    if not records:
        raise ValueError(f"{path}: a shard needs at least one snapshot")
    arrays = {key: np.stack([r[key] for r in records]) for key in records[0]}
    arrays["world_row"] = np.asarray(world_of, dtype=np.int32)
    arrays["world_ids"] = np.asarray([w for w, _, _ in worlds], dtype=np.int64)
    arrays["obstacles"] = np.stack([obstacles for _, obstacles, _ in worlds])
    size = write_shard(path, arrays, meta)
    return _entry(path, split, index, size, config, arrays)


def _entry(
    path: Path, split: str, index: int, size: int, config: EnvConfig, arrays: dict[str, np.ndarray]
) -> dict[str, Any]:
    return {
        "file": path.name,
        "split": split,
        "index": index,
        "worlds": arrays["world_ids"].tolist(),
        "snapshots": int(len(arrays["labels"])),
        "bytes": size,
        "sha256": file_sha256(path),
        "stats": shard_stats(config, arrays),
    }


def shard_stats(config: EnvConfig, arrays: dict[str, np.ndarray]) -> dict[str, list[int]]:
    """Histograms of one shard: expert labels (9 bins) and live-neighbour counts per
    live robot (0..N-1)."""
    active = arrays["active"]
    labels = arrays["labels"][active].astype(np.int64)
    pos = arrays["positions"]
    dist = np.linalg.norm(pos[:, :, None, :] - pos[:, None, :, :], axis=-1)
    link = (dist < config.r_com) & active[:, :, None] & active[:, None, :]
    link &= ~np.eye(config.n_robots, dtype=bool)[None]
    degree = link.sum(axis=2)[active]
    return {
        "labels": np.bincount(labels, minlength=config.n_actions).tolist(),
        "degree": np.bincount(degree, minlength=config.n_robots).tolist(),
    }


def reuse_shard(
    path: str | os.PathLike, split: str, index: int, config: EnvConfig, meta: dict[str, Any]
) -> dict[str, Any] | None:
    """The manifest entry of the valid shard at ``path`` when its header's ``meta``
    equals ``meta`` (a resume keeps it), else ``None`` (missing, damaged or written
    with other parameters: it is to be regenerated)."""
    path = Path(path)
    if not path.exists():
        return None
    try:
        arrays, stored = read_shard(path)
    except ShardError:
        return None
    if stored != json.loads(json.dumps(meta)):
        return None
    return _entry(path, split, index, path.stat().st_size, config, arrays)


def _write_json(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, path)


def _refuse_orphan_shards(out: Path) -> None:
    """Refuse ``out`` when it holds shard files but no manifest
    (:mod:`mrpp_env.datasets.generate`, "Storage")."""
    orphans = sorted(p.name for p in out.glob("*.shard"))
    if orphans:
        raise ValueError(
            f"{out} holds {len(orphans)} shard file(s) ({orphans[0]}, ...) but no {MANIFEST}: "
            "they belong to a data set whose manifest is gone, and generating here would "
            "overwrite them. Use a new --out folder, or delete those .shard files to "
            "regenerate in this one"
        )


def open_dataset_folder(out: str | os.PathLike, plan: dict[str, Any]) -> None:
    """Start (or resume) writing a data set with manifest fields ``plan`` into ``out``.

    Creates ``out``; refuses a folder whose manifest has another value for any key of
    ``plan``, or that holds shards but no manifest (:mod:`mrpp_env.datasets.generate`,
    "Storage"); writes ``{**plan, "complete": false}`` and deletes temporary files a
    killed writer left.

    Raises:
        ValueError: naming the folder and the differing key; ShardError for a manifest
            that is not JSON.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    manifest_path = out / MANIFEST
    if not manifest_path.exists():
        _refuse_orphan_shards(out)
    else:
        try:
            previous = json.loads(manifest_path.read_text())
        except ValueError as error:
            raise ShardError(f"{manifest_path}: not valid JSON ({error})") from error
        for key, value in plan.items():
            if json.loads(json.dumps(value)) != previous.get(key):
                raise ValueError(
                    f"{out} holds a data set with {key}={previous.get(key)!r}, not {value!r}: "
                    "use another --out folder (or delete this one)"
                )
    _write_json(manifest_path, {**plan, "complete": False})
    for stale in out.glob(".*.tmp-*"):
        stale.unlink()


def finish_manifest(
    out: str | os.PathLike, plan: dict[str, Any], entries: Sequence[dict[str, Any]]
) -> dict[str, Any]:
    """Write the complete manifest of ``out``: ``plan``, per split its worlds / snapshots
    / shards, the shard ``entries`` (in order, without their stats) and the label and
    neighbour-degree histograms summed over them. Returns what was written."""
    labels = np.sum([e["stats"]["labels"] for e in entries], axis=0).astype(int).tolist()
    degree = np.sum([e["stats"]["degree"] for e in entries], axis=0)
    splits = {
        split: {
            "worlds": sum(len(e["worlds"]) for e in entries if e["split"] == split),
            "snapshots": sum(e["snapshots"] for e in entries if e["split"] == split),
            "shards": sum(1 for e in entries if e["split"] == split),
        }
        for split in SPLITS
    }
    manifest = {
        **plan,
        "complete": True,
        "splits": splits,
        "shards": [{k: v for k, v in e.items() if k != "stats"} for e in entries],
        "label_histogram": labels,
        "degree_histogram": degree.astype(int).tolist(),
    }
    _write_json(Path(out) / MANIFEST, manifest)
    return manifest
