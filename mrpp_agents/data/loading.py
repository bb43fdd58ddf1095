"""Torch data loading of the expert data sets (:mod:`mrpp_env.datasets`).

One sample is one **team snapshot**: the K live robots of one stored team state, their
observations (re-assembled bit-exactly as the env returns them), their expert labels and
the team's communication graph (:mod:`mrpp_env.graph`).

Pieces
    :class:`TeamSnapshotDataset`
        ``torch.utils.data.Dataset`` of one split; ``dataset[i]`` is a
        :class:`TeamSample`. Worker-safe (see below).
    :class:`MultiRootDataset`
        the same split of several data set folders as one data set (e.g. an expert data
        set and the DAgger rounds' data sets, :mod:`mrpp_agents.dagger`).
    :func:`collate_teams`
        list of :class:`TeamSample` → :class:`TeamBatch` (the flat layout of
        :mod:`mrpp_agents.data.batching`).
    :class:`ShardBlockSampler`
        shuffling that stays cheap on sharded data (below).
    :func:`make_loader`
        a ``DataLoader`` wired with all of the above and a seeded generator.

Batch layout
    FLAT (graph-library style), not padded: :mod:`mrpp_agents.data.batching` (which owns
    :class:`TeamSample`, :class:`TeamBatch` and :func:`collate_teams`).

Worker safety and caching
    The dataset pickles only its plan (root folder, split, config, shard entries and an
    index), never decoded arrays: each process (the main one or a ``DataLoader``
    worker) decodes the shards it needs itself and keeps the last ``cache_shards``
    decoded shards in a small per-process LRU (default 4 shards; a 256-snapshot shard
    of 15 robots decodes to ~6 MB, it takes ~30 ms to decode and ~0.2 ms to assemble
    one sample). A cache inherited through ``fork`` is discarded (the cache is keyed
    by process id).

Shuffling
    A uniform permutation of a large split visits a different shard at nearly every
    sample, so with a small LRU it decodes a shard per sample (~100× slower).
    :class:`ShardBlockSampler` (``make_loader(shuffle=True)``) instead permutes the
    shards, groups them into blocks of ``block_shards`` (≤ the cache size), and
    permutes the samples within each block; ``shuffle="uniform"`` gives the plain
    permutation. Both are deterministic for a seed; successive epochs differ.

Torch is imported here (``mrpp_agents`` requires it); :mod:`mrpp_env` never imports it.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from mrpp_agents.data.augment import augmented
from mrpp_agents.data.batching import TeamSample, collate_teams
from mrpp_env.config import EnvConfig
from mrpp_env.datasets import DatasetReader
from mrpp_env.datasets.reader import Snapshot, load_checked_shard, snapshot_from_arrays

__all__ = [
    "MultiRootDataset",
    "ShardBlockSampler",
    "TeamSnapshotDataset",
    "make_loader",
]


class TeamSnapshotDataset(Dataset):
    """The team snapshots of one split of a generated data set.

    Args:
        root: data set folder (``manifest.json`` + shards).
        split: "train", "test" or "val".
        cache_shards: decoded shards kept per process (LRU, ≥ 1).
        verify_files: check each shard file's SHA-256 against the manifest when it is
            decoded (the payload checksum is always checked).

    Only the manifest is read here; shards are decoded lazily in the process that
    needs them (see the module docstring).
    """

    def __init__(
        self,
        root: str | os.PathLike,
        split: str = "train",
        cache_shards: int = 4,
        verify_files: bool = True,
    ) -> None:
        if not isinstance(cache_shards, int) or cache_shards < 1:
            raise ValueError(f"cache_shards must be an integer >= 1, got {cache_shards!r}")
        reader = DatasetReader(root, verify_files=verify_files)
        self.root = Path(root)
        self.split = split
        self.cache_shards = cache_shards
        self.verify_files = verify_files
        self._config = reader.config
        self.entries: list[dict[str, Any]] = reader.shards(split)
        counts = np.array([e["snapshots"] for e in self.entries], dtype=np.int64)
        self.shard_offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        """(S+1,) first split index of each shard."""
        self._cache: OrderedDict[int, dict[str, np.ndarray]] = OrderedDict()
        self._cache_pid = os.getpid()

    @property
    def config(self) -> EnvConfig:
        """The env config the data set was generated with."""
        return self._config

    @property
    def num_shards(self) -> int:
        return len(self.entries)

    def __len__(self) -> int:
        return int(self.shard_offsets[-1])

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_cache"] = OrderedDict()  # never ship decoded arrays to workers
        return state

    def locate(self, index: int) -> tuple[int, int]:
        """(shard number, row in the shard) of split index ``index``."""
        if not 0 <= index < len(self):
            raise IndexError(f"{self.split} has {len(self)} snapshots, got index {index}")
        shard = int(np.searchsorted(self.shard_offsets, index, side="right")) - 1
        return shard, int(index - self.shard_offsets[shard])

    def _shard(self, shard: int) -> dict[str, np.ndarray]:
        if self._cache_pid != os.getpid():  # inherited through fork: not ours
            self._cache = OrderedDict()
            self._cache_pid = os.getpid()
        arrays = self._cache.get(shard)
        if arrays is not None:
            self._cache.move_to_end(shard)
            return arrays
        arrays = load_checked_shard(self.root, self.entries[shard], self.verify_files, self._config)
        self._cache[shard] = arrays
        while len(self._cache) > self.cache_shards:
            self._cache.popitem(last=False)
        return arrays

    def snapshot(self, index: int) -> Snapshot:
        """The numpy :class:`mrpp_env.datasets.Snapshot` behind ``self[index]``."""
        index = int(index)
        if index < 0:
            index += len(self)
        shard, row = self.locate(index)
        return snapshot_from_arrays(self._config, self._shard(shard), row)

    def __getitem__(self, index: int) -> TeamSample:
        index = int(index)
        if index < 0:
            index += len(self)
        return TeamSample.from_snapshot(self.snapshot(index), index)


class MultiRootDataset(Dataset):
    """One split of several data set folders, concatenated in the order given.

    Index ``i`` runs over ``roots[0]``'s split, then ``roots[1]``'s, ...; a sample is
    the :class:`TeamSample` of that root's snapshot with ``index = i``. Splits are never
    mixed: every root contributes only its ``split`` shards (a root without any, e.g. a
    DAgger data set's "val", contributes nothing). :attr:`shard_offsets` concatenates
    the roots' shards, so :class:`ShardBlockSampler` (``make_loader(shuffle=True)``)
    shuffles over every shard of every root: the order is uniform over all snapshots.
    World ids are the roots' own (two roots may both have a world 0).

    Args:
        roots: data set folders (at least one), all generated with the same env config.
        split: "train", "test" or "val".
        cache_shards: decoded shards kept per process and root (LRU, >= 1).
        verify_files: as :class:`TeamSnapshotDataset`.

    Raises:
        ValueError: no roots, or a root whose env config differs from the first one's
            (naming the root and the first differing field).
    """

    def __init__(
        self,
        roots: Sequence[str | os.PathLike],
        split: str = "train",
        cache_shards: int = 4,
        verify_files: bool = True,
    ) -> None:
        if isinstance(roots, (str, os.PathLike)) or not len(roots):
            raise ValueError(
                f"MultiRootDataset needs a sequence of data set folders, got {roots!r}"
            )
        self.parts = [TeamSnapshotDataset(r, split, cache_shards, verify_files) for r in roots]
        first = self.parts[0].config.to_dict()
        for part in self.parts[1:]:
            other = part.config.to_dict()
            if other != first:
                key = next(
                    k for k in sorted(set(first) | set(other)) if first.get(k) != other.get(k)
                )
                raise ValueError(
                    f"data set {part.root} was generated with EnvConfig.{key}="
                    f"{other.get(key)!r}, {self.parts[0].root} with {first.get(key)!r}: "
                    "only data sets of the same env config can be trained on together"
                )
        self.roots = [part.root for part in self.parts]
        self.split = split
        self.cache_shards = cache_shards
        sizes = np.array([len(part) for part in self.parts], dtype=np.int64)
        self.root_offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        """(R+1,) first index of each root."""
        self.shard_offsets = np.concatenate(
            [[0]]
            + [part.shard_offsets[1:] + self.root_offsets[k] for k, part in enumerate(self.parts)]
        ).astype(np.int64)
        """(S+1,) first index of each shard, over the shards of every root."""

    @property
    def config(self) -> EnvConfig:
        """The env config of every root."""
        return self.parts[0].config

    def __len__(self) -> int:
        return int(self.root_offsets[-1])

    def snapshot(self, index: int) -> Snapshot:
        """The numpy snapshot behind ``self[index]``."""
        index = int(index)
        if index < 0:
            index += len(self)
        if not 0 <= index < len(self):
            raise IndexError(f"{self.split} has {len(self)} snapshots, got index {index}")
        k = int(np.searchsorted(self.root_offsets, index, side="right")) - 1
        return self.parts[k].snapshot(index - int(self.root_offsets[k]))

    def __getitem__(self, index: int) -> TeamSample:
        index = int(index)
        if index < 0:
            index += len(self)
        return TeamSample.from_snapshot(self.snapshot(index), index)


class ShardBlockSampler(Sampler[int]):
    """Shard-aware shuffling: permute shards, then samples within blocks of shards.

    Each epoch: the shards are permuted, cut into consecutive blocks of
    ``block_shards`` shards, and the split indices of each block are permuted; blocks
    follow each other. With ``block_shards`` ≤ the dataset's ``cache_shards`` each
    process decodes every shard about once per epoch.

    Args:
        dataset: the :class:`TeamSnapshotDataset`.
        block_shards: shards mixed together (default the dataset's ``cache_shards``).
        generator: torch generator (deterministic order for its seed).
    """

    def __init__(
        self,
        dataset: TeamSnapshotDataset,
        block_shards: int | None = None,
        generator: torch.Generator | None = None,
    ) -> None:
        self.offsets = torch.as_tensor(dataset.shard_offsets)
        self.block_shards = int(block_shards or dataset.cache_shards)
        if self.block_shards < 1:
            raise ValueError(f"block_shards must be >= 1, got {block_shards!r}")
        self.generator = generator

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def __iter__(self) -> Iterator[int]:
        order = torch.randperm(len(self.offsets) - 1, generator=self.generator).tolist()
        for start in range(0, len(order), self.block_shards):
            block = torch.cat(
                [
                    torch.arange(int(self.offsets[s]), int(self.offsets[s + 1]))
                    for s in order[start : start + self.block_shards]
                ]
            )
            perm = torch.randperm(len(block), generator=self.generator)
            yield from block[perm].tolist()


def make_loader(
    root: str | os.PathLike | TeamSnapshotDataset | MultiRootDataset,
    split: str = "train",
    batch_size: int = 16,
    shuffle: bool | str | None = None,
    num_workers: int = 0,
    seed: int = 0,
    drop_last: bool = False,
    pin_memory: bool = False,
    cache_shards: int = 4,
    persistent_workers: bool | None = None,
    prefetch_factor: int | None = None,
    augment: str = "none",
    **kwargs: Any,
) -> DataLoader:
    """A ``DataLoader`` of :class:`TeamBatch` es over one split.

    Args:
        root: data set folder, or an existing :class:`TeamSnapshotDataset` or
            :class:`MultiRootDataset`.
        split: "train", "test" or "val" (ignored when ``root`` is a dataset).
        batch_size: team snapshots per batch (the paper: 16).
        shuffle: ``True`` → :class:`ShardBlockSampler`, ``"uniform"`` → uniform
            permutation, ``False`` → split order; default ``True`` for "train" only.
        num_workers: loader processes (0 = in this process).
        seed: seeds the order (and the workers' base seed): the same seed gives the same
            batches whatever ``num_workers``; each new epoch (iteration) a new order.
        drop_last: drop the last incomplete batch.
        pin_memory: page-locked batches (needs an accelerator).
        cache_shards: per-process LRU size of decoded shards (also the shuffle block).
        persistent_workers: keep workers between epochs (default: when num_workers > 0).
        prefetch_factor: batches prefetched per worker (torch default when None).
        augment: ``"none"``, or ``"d4"``: each drawn snapshot transformed by a random
            symmetry of the square, deterministic for ``seed``
            (:mod:`mrpp_agents.data.augment`; for training loaders only).
        **kwargs: passed on to ``DataLoader``.
    """
    if isinstance(root, (TeamSnapshotDataset, MultiRootDataset)):
        dataset = root
        split = dataset.split
    else:
        dataset = TeamSnapshotDataset(root, split, cache_shards=cache_shards)
    if shuffle is None:
        shuffle = split == "train"
    # Two generators: the sampler's draws then do not depend on how often the loader
    # draws its workers' base seed (once per epoch, or once with persistent workers).
    order = torch.Generator().manual_seed(int(seed))
    generator = torch.Generator().manual_seed(int(seed) + 1)
    if shuffle == "uniform":
        sampler: Sampler[int] = torch.utils.data.RandomSampler(dataset, generator=order)
    elif shuffle is True:
        sampler = ShardBlockSampler(dataset, generator=order)
    elif shuffle is False:
        sampler = torch.utils.data.SequentialSampler(dataset)
    else:
        raise ValueError(f"shuffle must be True, False or 'uniform', got {shuffle!r}")
    dataset, sampler = augmented(dataset, sampler, order, augment)
    if persistent_workers is None:
        persistent_workers = num_workers > 0
    if num_workers > 0 and prefetch_factor is not None:
        kwargs["prefetch_factor"] = prefetch_factor
    return DataLoader(
        dataset,
        batch_size=batch_size,
        sampler=sampler,
        num_workers=num_workers,
        collate_fn=collate_teams,
        pin_memory=pin_memory,
        drop_last=drop_last,
        generator=generator,
        persistent_workers=persistent_workers,
        **kwargs,
    )
