"""What one behaviour-cloning run trains and how: :class:`TrainConfig` (the
optimisation and speed settings, paper defaults), :data:`RESUMABLE` (the fields a
resume may change) and :class:`ModelSpec` (the network: name, hops, options).
The protocol they configure is documented in :mod:`mrpp_agents.bc.train`, which
re-exports these names.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import torch

from mrpp_agents.data.augment import AUGMENTATIONS, Augment
from mrpp_agents.nn import PolicyNet
from mrpp_env._util.validation import check_bool, check_choice, check_float, check_int, from_fields
from mrpp_env.config import EnvConfig

__all__ = ["NEIGHBOURS", "RESUMABLE", "ModelSpec", "Neighbours", "TrainConfig"]

_OWNER = "TrainConfig"

Neighbours = Literal["own", "shuffled"]
NEIGHBOURS: tuple[str, ...] = ("own", "shuffled")
"""What a GNN's messages come from: ``"own"`` (its team, the default) or ``"shuffled"``
(the open-loop control of :mod:`mrpp_agents.data.controls`)."""


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters of one behaviour-cloning run (paper defaults).

    ``channels_last``, ``threads``, ``compile`` and ``amp`` only change how the steps run
    (:mod:`mrpp_agents.bc.train`, *Speed*): ``threads`` and ``compile`` give the same results up to
    float rounding; ``channels_last`` (CPU BatchNorm's precision drops to ~1e-4) and
    ``amp`` (float16 autocast on CUDA, bfloat16 on CPU) trade precision for speed, so
    they are off by default.

    ``augment="d4"`` trains on the training snapshots each transformed by a random
    symmetry of the square (rotations by 90° and mirrors; per snapshot and per epoch,
    seeded; :mod:`mrpp_agents.data.augment`); validation and test are never augmented.
    """

    epochs: int = 100
    iterations: int = 1000
    batch_size: int = 16
    lr: float = 1e-3
    weight_decay: float = 1e-4
    seed: int = 0
    num_workers: int = 0
    device: str = "cpu"
    channels_last: bool = False
    threads: int = 0
    compile: bool = False
    amp: bool = False
    augment: Augment = "none"
    neighbours: Neighbours = "own"

    def __post_init__(self) -> None:
        for name in ("epochs", "iterations", "batch_size"):
            check_int(_OWNER, name, getattr(self, name), 1)
        for name in ("lr", "weight_decay"):
            check_float(_OWNER, name, getattr(self, name), strict=False)
        check_int(_OWNER, "seed", self.seed, 0)
        check_int(_OWNER, "num_workers", self.num_workers, 0)
        check_int(_OWNER, "threads", self.threads, 0)
        for name in ("channels_last", "compile", "amp"):
            check_bool(_OWNER, name, getattr(self, name))
        check_choice(_OWNER, "augment", self.augment, AUGMENTATIONS)
        check_choice(_OWNER, "neighbours", self.neighbours, NEIGHBOURS)
        if self.device.startswith("cuda") and not torch.cuda.is_available():
            raise ValueError(f"TrainConfig.device={self.device!r} but CUDA is not available")

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> TrainConfig:
        """From ``config.json``'s ``"training"`` (unknown keys are an error; fields the
        file predates take their defaults)."""
        return from_fields(cls, data)


RESUMABLE: dict[str, str] = {
    "epochs": "a new total number of epochs; training continues up to it",
    "num_workers": "loader processes; the data order does not depend on them",
    "device": "where the resumed run computes (recorded; not bit-reproducible across devices)",
    "compile": "torch.compile of the network (same results up to float rounding)",
    "threads": "torch threads of the run (same results up to float rounding)",
}
"""The :class:`TrainConfig` fields a resume may change, and what that means."""


_ENV_DERIVED = ("name", "hops", "map_size", "n_actions", "r_com", "in_channels")
"""Keys of :meth:`PolicyNet.config` that are not options (set from the data set)."""


@dataclass(frozen=True)
class ModelSpec:
    """Which network a run trains: ``name`` (:data:`mrpp_agents.nn.NETWORKS`), ``hops``
    and extra :class:`PolicyNet` ``options`` (a mapping, stored as sorted pairs)."""

    name: str
    hops: int = 2
    options: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        options = self.options.items() if isinstance(self.options, Mapping) else self.options
        object.__setattr__(self, "options", tuple(sorted((str(k), v) for k, v in options)))

    @classmethod
    def resumed(
        cls,
        name: str,
        hops: int | None,
        options: Mapping[str, Any] | None,
        stored: Mapping[str, Any],
    ) -> ModelSpec:
        """The spec of a resume: ``hops`` / ``options`` given as ``None`` are the stored
        network's (``stored`` = ``config.json``'s ``"model"``); given ones are kept
        (and compared with the stored network by
        :func:`mrpp_agents.bc.train.train`)."""
        if options is None:
            options = {k: v for k, v in stored.items() if k not in _ENV_DERIVED}
        return cls(name, stored.get("hops", 2) if hops is None else hops, options)

    def build(self, env: EnvConfig) -> PolicyNet:
        """The network for observations of ``env`` (map size, map channels, actions,
        r_com).

        Raises:
            ValueError: ``options`` name an ``in_channels`` other than the data set's
                ``env.map_channels`` (naming both and the fields that set it).
        """
        options = dict(self.options)
        channels = options.pop("in_channels", env.map_channels)
        if channels != env.map_channels:
            raise ValueError(
                f"PolicyNet.in_channels={channels!r}, but the data set's local maps have "
                f"{env.map_channels} channels (EnvConfig {env.channel_fields()}): "
                "train on a data set of the network's map channels"
            )
        return PolicyNet(
            self.name,
            hops=self.hops,
            map_size=env.local_map_size,
            n_actions=env.n_actions,
            r_com=env.r_com,
            in_channels=channels,
            **options,
        )
