"""Read a generated data set: manifest, shards, and team snapshots as observations.

:class:`DatasetReader` validates the manifest and, on first access, each shard (see
:mod:`mrpp_env.datasets.shards`); :class:`Snapshot` re-assembles the observations
(bit-identical to the env's) and the communication graph of one stored team state.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from mrpp_env import obstacle_memory
from mrpp_env.config import EnvConfig
from mrpp_env.datasets.shards import (
    FORMAT_VERSION,
    REGENERATE_HINT,
    ShardError,
    file_sha256,
    read_shard,
)
from mrpp_env.datasets.writer import MANIFEST, SPLITS
from mrpp_env.graph import CommGraph, communication_graph
from mrpp_env.observation import TeamObservation, assemble_observations


@dataclass(frozen=True, eq=False)
class Snapshot:
    """One stored team state (N robots, R rays, M obstacles).

    Attributes:
        world: global world id.
        obstacles: (M, 5) float64.
        starts: (N, 2) float64 start of the episode the state belongs to (replay it
            with ``WorldLayout(obstacles, starts, goals)``; equals ``positions`` for
            "snapshot" data sets).
        positions, goals: (N, 2) float64 metres.
        active: (N,) bool live robots (the others are parked).
        lidar: (N, R) float32 metres (zeros for inactive robots).
        visible: (N, N) bool teammates in line of sight within r_fov.
        labels: (N,) int8 expert actions, -1 for inactive robots.
        distance: (N,) float32 geodesic distance to goal (nan for inactive robots).
        costs: (N, 9) float32 geodesic cost of each action in metres
            (:func:`mrpp_env.planner.expert_decisions`; ``inf`` for a colliding move,
            nan rows for inactive robots).
        step: env step of the state (0 for "snapshot" data sets).
        trail: (N, T, 2) float64 each robot's own trail (world points, NaN where none;
            :mod:`mrpp_env.observation`) when ``config.trail_length = T > 0``, else
            None.
        memory: (N, G, G) bool each robot's obstacle memory
            (:mod:`mrpp_env.obstacle_memory`, this state's scan included) when
            ``config.memory_scale > 0``, else None.
    """

    config: EnvConfig
    world: int
    obstacles: np.ndarray
    starts: np.ndarray
    positions: np.ndarray
    goals: np.ndarray
    active: np.ndarray
    lidar: np.ndarray
    visible: np.ndarray
    labels: np.ndarray
    distance: np.ndarray
    costs: np.ndarray
    step: int
    trail: np.ndarray | None = None
    memory: np.ndarray | None = None

    @property
    def robot_ids(self) -> np.ndarray:
        """(K,) int64 indices of the live robots (the rows of :meth:`observations`)."""
        return np.flatnonzero(self.active)

    def observations(self) -> TeamObservation:
        """The live robots' observations, exactly as the env returned them."""
        ids = self.robot_ids
        return assemble_observations(
            self.config,
            self.positions,
            self.goals,
            self.active,
            ids,
            self.lidar[ids],
            self.visible[ids],
            None if self.trail is None else self.trail[ids],
            None if self.memory is None else self.memory[ids],
        )

    def graph(self) -> CommGraph:
        """Communication graph of the live robots (see :mod:`mrpp_env.graph`)."""
        agents = [f"robot_{i}" for i in range(self.config.n_robots)]
        return communication_graph(self.positions, self.active, self.config.r_com, agents)


class DatasetReader:
    """A data set folder written by :func:`mrpp_env.datasets.generate_dataset`.

    Args:
        root: the folder holding ``manifest.json`` and the shards.
        verify_files: also check each shard file's SHA-256 against the manifest when
            it is first loaded (the shard's own payload checksum is always checked).

    Raises:
        ShardError: missing / invalid / incomplete manifest or a wrong format version.
    """

    def __init__(self, root: str | os.PathLike, verify_files: bool = True) -> None:
        self.root = Path(root)
        path = self.root / MANIFEST
        try:
            manifest = json.loads(path.read_text())
        except FileNotFoundError as error:
            raise ShardError(f"{path}: no manifest (not a data set folder?)") from error
        except ValueError as error:
            raise ShardError(f"{path}: manifest is not valid JSON ({error})") from error
        if manifest.get("format_version") != FORMAT_VERSION:
            raise ShardError(
                f"{path}: format version {manifest.get('format_version')!r}, this package "
                f"reads {FORMAT_VERSION}; {REGENERATE_HINT}"
            )
        if not manifest.get("complete"):
            raise ShardError(f"{path}: generation did not finish; rerun it to resume")
        self.manifest: dict[str, Any] = manifest
        self.config = EnvConfig.from_dict(manifest["config"])
        self.verify_files = verify_files
        self._cache: dict[str, dict[str, np.ndarray]] = {}

    def shards(self, split: str) -> list[dict[str, Any]]:
        """Manifest entries of the shards of ``split``, in order."""
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
        return [s for s in self.manifest["shards"] if s["split"] == split]

    def __len__(self) -> int:
        return int(self.manifest["snapshots"])

    def split_size(self, split: str) -> int:
        return sum(s["snapshots"] for s in self.shards(split))

    def load_shard(self, entry: dict[str, Any]) -> dict[str, np.ndarray]:
        """The arrays of one shard (validated; cached by file name)."""
        name = entry["file"]
        if name not in self._cache:
            self._cache[name] = load_checked_shard(self.root, entry, self.verify_files, self.config)
        return self._cache[name]

    @cached_property
    def _index(self) -> dict[str, list[tuple[dict[str, Any], int]]]:
        return {
            split: [(e, i) for e in self.shards(split) for i in range(e["snapshots"])]
            for split in SPLITS
        }

    def snapshot(self, split: str, index: int) -> Snapshot:
        """Snapshot ``index`` of ``split`` (0-based, shard order)."""
        entries = self._index[split] if split in SPLITS else self.shards(split)
        if not 0 <= index < len(entries):
            raise IndexError(f"{split} has {len(entries)} snapshots, got index {index}")
        entry, row = entries[index]
        return snapshot_from_arrays(self.config, self.load_shard(entry), row)


def load_checked_shard(
    root: str | os.PathLike,
    entry: dict[str, Any],
    verify_files: bool = True,
    config: EnvConfig | None = None,
) -> dict[str, np.ndarray]:
    """Read the shard of manifest ``entry`` under ``root``, checking it against the
    manifest (file SHA-256 when ``verify_files``, snapshot count; with the data set's
    ``config``, the trail and memory arrays, :func:`check_history_arrays`) on top of
    the shard's own validation. Raises :class:`ShardError` naming the file."""
    path = Path(root) / entry["file"]
    if verify_files and path.exists() and file_sha256(path) != entry["sha256"]:
        raise ShardError(f"{path}: file checksum differs from the manifest")
    arrays, _ = read_shard(path)
    if len(arrays["labels"]) != entry["snapshots"]:
        raise ShardError(
            f"{path}: {len(arrays['labels'])} snapshots, manifest says {entry['snapshots']}"
        )
    if config is not None:
        check_history_arrays(path, config, arrays)
    return arrays


def check_history_arrays(
    path: Path | str, config: EnvConfig, arrays: dict[str, np.ndarray]
) -> None:
    """A shard holds the ``"trail"`` array (S, N, T, 2) exactly when ``config.trail_length
    = T > 0`` and the ``"memory"`` array (S, N, ceil(G²/8)) uint8 exactly when
    ``config.memory_scale > 0``. Raises :class:`ShardError` naming the file, the field
    and the values."""
    s, n, g = len(arrays["labels"]), config.n_robots, config.memory_grid_size
    wanted = {
        "trail": ("trail_length", config.trail_length, (s, n, config.trail_length, 2)),
        "memory": ("memory_scale", config.memory_scale, (s, n, (g * g + 7) // 8)),
    }
    for key, (name, value, want) in wanted.items():
        array = arrays.get(key)
        if not value and array is None:
            continue
        if array is None or array.shape != want:
            got = "none" if array is None else f"one of shape {tuple(array.shape)}"
            need = f"a {key} array of shape {want}" if value else f"no {key} array"
            raise ShardError(
                f"{path}: EnvConfig.{name}={value} needs {need}, the shard has {got}; "
                f"{REGENERATE_HINT}"
            )


def snapshot_from_arrays(config: EnvConfig, arrays: dict[str, np.ndarray], row: int) -> Snapshot:
    """Snapshot ``row`` of a shard's arrays."""
    world_row = int(arrays["world_row"][row])
    return Snapshot(
        config=config,
        world=int(arrays["world_ids"][world_row]),
        obstacles=arrays["obstacles"][world_row],
        starts=arrays["starts"][row],
        positions=arrays["positions"][row],
        goals=arrays["goals"][row],
        active=arrays["active"][row],
        lidar=arrays["lidar"][row],
        visible=arrays["visible"][row],
        labels=arrays["labels"][row],
        distance=arrays["distance"][row],
        costs=arrays["costs"][row],
        step=int(arrays["step"][row]),
        trail=arrays["trail"][row] if "trail" in arrays else None,
        memory=(
            obstacle_memory.unpack(arrays["memory"][row], config.memory_grid_size)
            if "memory" in arrays
            else None
        ),
    )
