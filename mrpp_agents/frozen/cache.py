"""Encoder-feature caches: a trained network's observation features for every live robot
of every split of a data set, computed once, so that interaction layers and action
mappers ("heads") can be trained on them for many steps and seeds at little cost.

A cache is a folder:

================  ===========================================================
``cache.json``    ``{"format": CACHE_FORMAT, "encoder": {"run", "best_sha256",
                  "model"}, "data": {"root", "dataset", "manifest_sha256"},
                  "features": F, "splits": {split: {"snapshots", "robots",
                  "edges", "sha256"}}}``
``{split}.npz``   plain arrays (no pickled objects; read with
                  ``allow_pickle=False`` after its SHA-256 is checked):
                  ``features`` (N, F) float32, ``labels`` (N,) int64, ``costs``
                  (N, 9) float32, ``node_ptr`` (S+1,) int64, ``edge_index``
                  (2, E) int64 *node-local* per snapshot, ``edge_ptr`` (S+1,)
                  int64, ``edge_attr`` (E, 2) float32, ``worlds`` (S,) int64
================  ===========================================================

with S snapshots, N live robots and E directed edges in the split, robots and edges in
the data set's split order (the order of :func:`mrpp_agents.evaluation.offline.network_predictions`).

Choices:

* Features are the encoder's output in ``eval()`` mode (BatchNorm with its running
  statistics), which is what the deployed network computes.
* The cache records the SHA-256 of the encoder run's ``best.pt`` and of the data set's
  manifest; :func:`load_cache` refuses a cache whose files do not match their recorded
  checksums, and a head trainer refuses a cache whose encoder checkpoint changed.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from mrpp_agents.data.loading import make_loader
from mrpp_agents.nn import PolicyNet
from mrpp_agents.runs.checkpoint import (
    BEST_FILE,
    CheckpointError,
    load_network,
    read_json,
    sha256_file,
    write_json_atomic,
)
from mrpp_env.datasets import DatasetReader
from mrpp_env.datasets.writer import MANIFEST

__all__ = ["CACHE_FILE", "CACHE_FORMAT", "SPLITS", "CachedSplit", "build_cache", "load_cache"]

CACHE_FORMAT = "mrpp-feature-cache/1"
CACHE_FILE = "cache.json"
SPLITS = ("train", "val", "test")
_ARRAYS = ("features", "labels", "costs", "node_ptr", "edge_index", "edge_ptr", "edge_attr")


@dataclass(frozen=True)
class CachedSplit:
    """One split of a feature cache as tensors (shapes in the module docstring)."""

    features: torch.Tensor
    labels: torch.Tensor
    costs: torch.Tensor
    node_ptr: torch.Tensor
    edge_index: torch.Tensor
    edge_ptr: torch.Tensor
    edge_attr: torch.Tensor
    worlds: torch.Tensor

    @property
    def num_snapshots(self) -> int:
        return int(self.worlds.shape[0])

    @property
    def num_robots(self) -> int:
        return int(self.labels.shape[0])

    def batch(self, snapshots: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """The teams ``snapshots`` (1-D int64) joined into one graph:
        ``(features (n, F), edge_index (2, e) batch-global, edge_attr (e, 2),
        labels (n,), node_world (n,))``; an empty index gives empty tensors."""
        starts, ends = self.node_ptr[snapshots], self.node_ptr[snapshots + 1]
        estarts, eends = self.edge_ptr[snapshots], self.edge_ptr[snapshots + 1]
        nodes = _ranges(starts, ends)
        edges = _ranges(estarts, eends)
        # node-local edge indices shifted by each team's offset in the batch
        sizes = ends - starts
        offsets = torch.cumsum(sizes, 0) - sizes
        edge_team = torch.repeat_interleave(torch.arange(len(snapshots)), eends - estarts)
        edge_index = self.edge_index[:, edges] + offsets[edge_team][None, :]
        node_world = torch.repeat_interleave(self.worlds[snapshots], sizes)
        return (
            self.features[nodes],
            edge_index,
            self.edge_attr[edges],
            self.labels[nodes],
            node_world,
        )


def _ranges(starts: torch.Tensor, ends: torch.Tensor) -> torch.Tensor:
    """``cat([arange(s, e) for s, e in zip(starts, ends)])`` without a Python loop."""
    sizes = ends - starts
    total = int(sizes.sum())
    if total == 0:
        return torch.zeros(0, dtype=torch.int64)
    offsets = torch.cumsum(sizes, 0) - sizes
    within = torch.arange(total) - torch.repeat_interleave(offsets, sizes)
    return torch.repeat_interleave(starts, sizes) + within


@torch.no_grad()
def _encode_split(net: PolicyNet, data: Path, split: str, bar) -> dict[str, np.ndarray]:
    parts: dict[str, list[np.ndarray]] = {k: [] for k in (*_ARRAYS, "worlds")}
    node_ptr, edge_ptr = [0], [0]
    for batch in make_loader(data, split, batch_size=64, shuffle=False):
        parts["features"].append(net.encode(batch.local_map).numpy())
        parts["labels"].append(batch.labels.numpy())
        parts["costs"].append(batch.costs.numpy().astype(np.float32))
        parts["edge_attr"].append(batch.edge_attr.numpy())
        parts["worlds"].append(batch.worlds.numpy())
        local = batch.edge_index - batch.ptr[batch.batch[batch.edge_index[1]]][None, :]
        parts["edge_index"].append(local.numpy())
        node_ptr.extend((node_ptr[-1] + batch.ptr[1:]).tolist())
        edge_ptr.extend((edge_ptr[-1] + batch.edge_ptr[1:]).tolist())
        bar.update(batch.num_teams)
    features = net.features
    return {
        "features": _cat(parts["features"], np.float32, (features,)),
        "labels": _cat(parts["labels"], np.int64),
        "costs": _cat(parts["costs"], np.float32, (9,)),
        "node_ptr": np.asarray(node_ptr, dtype=np.int64),
        "edge_index": np.concatenate(parts["edge_index"], axis=1).astype(np.int64)
        if parts["edge_index"]
        else np.zeros((2, 0), np.int64),
        "edge_ptr": np.asarray(edge_ptr, dtype=np.int64),
        "edge_attr": _cat(parts["edge_attr"], np.float32, (2,)),
        "worlds": _cat(parts["worlds"], np.int64),
    }


def _cat(parts: list[np.ndarray], dtype, tail: tuple[int, ...] = ()) -> np.ndarray:
    return np.concatenate(parts).astype(dtype) if parts else np.zeros((0, *tail), dtype)


def build_cache(
    encoder_run: str | os.PathLike,
    data: str | os.PathLike,
    out: str | os.PathLike,
    progress: bool = True,
) -> Path:
    """Encode every split of data set ``data`` with the encoder of run directory
    ``encoder_run`` (its ``best.pt``, checksum-verified) into cache folder ``out``.

    An existing complete cache of the same encoder checkpoint and data set is kept
    (returned as is: a resumed harness does not encode twice); one of another encoder
    or data set is a :class:`ValueError` naming the difference. Files are written
    atomically and ``cache.json`` last, so an interrupted build is redone.
    """
    encoder_run, data, out = Path(encoder_run), Path(data), Path(out)
    net = load_network(encoder_run, BEST_FILE)
    record = {
        "format": CACHE_FORMAT,
        "encoder": {
            "run": str(encoder_run.resolve()),
            "best_sha256": sha256_file(encoder_run / BEST_FILE),
            "model": net.config(),
        },
        "data": {
            "root": str(data.resolve()),
            "dataset": str(DatasetReader(data).manifest["dataset"]),
            "manifest_sha256": sha256_file(data / MANIFEST),
        },
        "features": net.features,
    }
    if (out / CACHE_FILE).is_file():
        stored = read_json(out / CACHE_FILE, "feature cache")
        for key in ("encoder", "data"):
            for field in ("best_sha256", "manifest_sha256"):
                if field in stored.get(key, {}) and stored[key][field] != record[key][field]:
                    raise ValueError(
                        f"{out / CACHE_FILE}: holds the features of another {key} "
                        f"({field} {stored[key][field]!r}, now {record[key][field]!r}); "
                        "pick another folder or delete it"
                    )
        load_cache(out)  # verifies every split's checksum
        return out
    out.mkdir(parents=True, exist_ok=True)
    total = sum(DatasetReader(data).split_size(s) for s in SPLITS)
    splits: dict[str, Any] = {}
    with tqdm(total=total, desc="encode features", unit="snapshot", disable=not progress) as bar:
        for split in SPLITS:
            arrays = _encode_split(net, data, split, bar)
            path = out / f"{split}.npz"
            tmp = path.with_suffix(".npz.tmp")
            with tmp.open("wb") as f:
                np.savez(f, **arrays)
            os.replace(tmp, path)
            splits[split] = {
                "snapshots": int(arrays["worlds"].shape[0]),
                "robots": int(arrays["labels"].shape[0]),
                "edges": int(arrays["edge_index"].shape[1]),
                "sha256": sha256_file(path),
            }
    write_json_atomic({**record, "splits": splits}, out / CACHE_FILE)
    return out


def load_cache(cache: str | os.PathLike) -> tuple[dict[str, Any], dict[str, CachedSplit]]:
    """``(cache.json, {split: CachedSplit})`` of a cache folder, every file checked
    against its recorded SHA-256 (:class:`~mrpp_agents.runs.checkpoint.CheckpointError`
    naming the file otherwise) and read without unpickling."""
    cache = Path(cache)
    if not (cache / CACHE_FILE).is_file():
        raise CheckpointError(f"{cache}: not a feature cache (no {CACHE_FILE})")
    record = read_json(cache / CACHE_FILE, "feature cache")
    if record.get("format") != CACHE_FORMAT:
        raise CheckpointError(
            f"{cache / CACHE_FILE}: format {record.get('format')!r}, expected {CACHE_FORMAT!r}"
        )
    splits = {}
    for split in SPLITS:
        path = cache / f"{split}.npz"
        expected = record.get("splits", {}).get(split, {}).get("sha256")
        if not path.is_file() or sha256_file(path) != expected:
            raise CheckpointError(
                f"{path}: missing or does not match its checksum in {CACHE_FILE} "
                "(corrupted or replaced?); delete the cache folder to rebuild it"
            )
        with np.load(path, allow_pickle=False) as arrays:
            splits[split] = CachedSplit(
                **{k: torch.from_numpy(arrays[k].copy()) for k in (*_ARRAYS, "worlds")}
            )
    return record, splits
