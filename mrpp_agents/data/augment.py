"""Training-data augmentation by the 8 symmetries of the square (``TrainConfig.augment``).

``"d4"``: every training team snapshot a loader draws gets one symmetry, uniform over the
8 elements of :data:`mrpp_env.datasets.symmetry.ELEMENTS`, drawn afresh for every draw of
the snapshot (so per sample and per epoch), and applied to the whole team at once (all
robots' observations, labels and costs and the graph: one symmetry per snapshot keeps
the team consistent). The transform is the numpy one,
:func:`~mrpp_env.datasets.symmetry.transform_snapshot`: the stored world state is mapped
about the arena centre and the observations are re-assembled by the env's rasteriser, so
an augmented sample is exactly the sample of the transformed world (bit for bit,
``tests/mrpp_env/test_symmetry.py``). ``"none"`` (the default) leaves the loader as it
was: no wrapper, the same batches.

Determinism
    :class:`SymmetrySampler` wraps the loader's sampler and yields ``(index, element)``
    pairs. The elements of one pass over the split are drawn from a numpy generator
    seeded by a hash of the order generator's state at the start of the pass; the order
    generator itself is not drawn from, so an augmented run visits the snapshots in the
    same order as an unaugmented run of the same seed, and its symmetries are fixed by
    the seed (whatever ``num_workers``: the sampler runs in the main process). Re-seeding
    the order generator (``mrpp_agents.bc.steps.EpochLoader``) re-seeds them too. A
    sequential loader (``shuffle=False``) never advances that generator, so it repeats
    the same symmetries on every pass of the same seed. Only the training loaders are
    augmented (``mrpp_agents.bc.train`` never passes ``augment`` to validation or test).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterator
from typing import Any, Literal

import numpy as np
import torch
from torch.utils.data import Dataset, Sampler

from mrpp_agents.data.batching import TeamSample
from mrpp_env.datasets.symmetry import ELEMENTS, transform_snapshot

__all__ = ["AUGMENTATIONS", "Augment", "AugmentedDataset", "SymmetrySampler", "augmented"]

Augment = Literal["none", "d4"]
AUGMENTATIONS: tuple[str, ...] = ("none", "d4")
"""The values of ``TrainConfig.augment`` (module docstring)."""


class AugmentedDataset(Dataset):
    """A team-snapshot dataset (``mrpp_agents.data.loading.TeamSnapshotDataset`` or
    ``MultiRootDataset``) whose items are indexed by ``(index, element)``: the
    :class:`TeamSample` of snapshot ``index`` transformed by ``ELEMENTS[element]``
    (a plain ``index`` means the identity). ``split``, ``config``, ``shard_offsets`` and
    ``cache_shards`` are the wrapped dataset's."""

    def __init__(self, dataset: Any) -> None:
        self.dataset = dataset
        self.split = dataset.split
        self.shard_offsets = dataset.shard_offsets
        self.cache_shards = dataset.cache_shards

    @property
    def config(self):
        return self.dataset.config

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, item: int | tuple[int, int]) -> TeamSample:
        index, element = item if isinstance(item, tuple) else (item, 0)
        snapshot = self.dataset.snapshot(int(index))
        if element:
            snapshot = transform_snapshot(snapshot, ELEMENTS[int(element)])
        return TeamSample.from_snapshot(snapshot, int(index))


def _pass_seed(generator: torch.Generator) -> int:
    """A 256-bit seed from the generator's current state (it is not advanced)."""
    return int.from_bytes(hashlib.sha256(generator.get_state().numpy().tobytes()).digest(), "big")


class SymmetrySampler(Sampler):
    """``(index, element)`` pairs: ``sampler``'s indices, each with a uniform element
    (0..7) drawn per pass from ``generator``'s state at the start of the pass (module
    docstring). ``generator`` is the order generator (the one ``sampler`` draws from,
    if any); it is exposed as :attr:`generator` so that re-seeding it works as on the
    wrapped sampler."""

    def __init__(self, sampler: Sampler[int], generator: torch.Generator) -> None:
        self.sampler = sampler
        self.generator = generator

    def __len__(self) -> int:
        return len(self.sampler)

    def __iter__(self) -> Iterator[tuple[int, int]]:
        rng = np.random.default_rng(_pass_seed(self.generator))  # before the order draws
        elements = rng.integers(len(ELEMENTS), size=len(self.sampler))
        for index, element in zip(self.sampler, elements, strict=True):
            yield int(index), int(element)


def augmented(
    dataset: Any, sampler: Sampler[int], generator: torch.Generator, augment: str
) -> tuple[Any, Sampler]:
    """The dataset and sampler a loader uses for ``augment`` (:data:`AUGMENTATIONS`):
    unchanged for ``"none"``, :class:`AugmentedDataset` + :class:`SymmetrySampler` for
    ``"d4"``."""
    if augment == "none":
        return dataset, sampler
    if augment == "d4":
        return AugmentedDataset(dataset), SymmetrySampler(sampler, generator)
    raise ValueError(f"augment must be one of {AUGMENTATIONS}, got {augment!r}")
