"""Generate the paper's expert data sets: sharded, deterministic, resumable.

Data sets
    :mod:`mrpp_env.datasets.families`: the paper's ``simple-grid``, ``simple-random``,
    ``complex-grid``, ``complex-random`` (map type × placement) and our ``walls-grid``
    / ``walls-random`` (long walls, exact goals: communication matters); every other
    parameter from the base config, by default the env defaults.
Worlds and snapshots
    World ``w`` (0, 1, …) draws everything from ``np.random.default_rng([seed,
    stream, w])`` (``stream`` fixed per data set name), so its content does not depend on the number of workers or on
    which other worlds exist. Each world gives ``snapshots_per_world`` team snapshots
    (default 4; the last world may give fewer so that the total is exactly the number
    asked for):

    * ``source="snapshot"`` (default, as the paper): every snapshot is a fresh placement
      of starts and goals (per the data set's placement rule) on the world's obstacles;
      the snapshot is the team at its starts.
    * ``source="rollout"``: one placement, an expert-driven episode in the env, and the
      snapshots are states sampled uniformly (without replacement) among its steps
      that still have a live robot; finished robots are parked (inactive) there.
Splits
    By world, 3:1:1 train:test:val, cyclically: world ``w`` belongs to
    ``("train", "train", "train", "test", "val")[w % 5]``. No world is in two splits.
Sample
    One snapshot = the world's obstacles and, per robot, its episode start (equal to
    its position for "snapshot" data sets), position, goal, whether it is live, its float32 lidar ranges, which teammates it sees (line of sight), its
    expert label, its geodesic distance to goal and the geodesic cost of each of its 9
    actions (:func:`mrpp_env.planner.expert_decisions`: ``l_step + d`` after the move,
    ``inf`` for a colliding move; the tie-aware accuracy and the regret of a prediction
    are read from them); with ``trail_length = T > 0`` also its own trail (``trail``,
    (N, T, 2) world points, NaN where none: the local map's channel 3; a "snapshot"
    team stands at its starts, so its trails are empty: use ``source="rollout"`` to
    learn from them); with ``memory_scale > 0`` also its obstacle memory (``memory``,
    the (G, G) grid of :mod:`mrpp_env.obstacle_memory` bit-packed, (N, ceil(G²/8)) uint8:
    the memory channel; a "snapshot" team remembers only its first scan). Observations
    (local maps included)
    and the communication graph are re-assembled from these at load time, bit-exactly
    (:func:`mrpp_env.observation.assemble_observations`): storing the 3×40×40 maps would
    cost 19 KB per robot, the lidar costs ~0.7 KB per robot after shuffle + zlib.
Storage
    Shards ``{split}-{index:05d}.shard`` (:mod:`mrpp_env.datasets.shards`) of up to
    ``snapshots_per_shard`` snapshots of consecutive worlds of one split, and
    ``manifest.json`` with the plan (data set, source, seed, counts, config), every
    shard's split, worlds, snapshot count, size and SHA-256, and label / neighbour
    statistics. A run writes the manifest first (``"complete": false``) and rewrites it
    when done; rerunning the same command skips every shard that is already on disk and
    valid (resume), regenerates shards that are missing or damaged, and refuses a
    folder that holds a data set generated with other parameters, or shards without a
    manifest (they belong to a data set whose manifest is gone; nothing is overwritten).
Worker processes
    ``workers > 1`` runs a ``multiprocessing`` pool (fork on POSIX). Each worker ends
    itself when the process that started it dies, so a killed ``mrpp generate`` leaves
    no worker running beside its rerun: on Linux through ``prctl(PR_SET_PDEATHSIG,
    SIGKILL)`` (immediate, even inside a long compiled call), everywhere through a
    daemon thread that polls ``os.getppid()`` every :data:`mrpp_env.processes.PARENT_POLL_SECONDS`. A
    worker killed mid-shard leaves at most a temporary file, which the rerun deletes.
Modules
    This one owns the plan (worlds → splits → shards, :func:`plan_shards`), the world
    seeds (:func:`world_rng`), the shard jobs and their worker pool
    (:func:`generate_dataset`). The building blocks, also used by other writers of the
    same format (``mrpp_agents.dagger`` writes the states its policies visit with them)
    and re-exported here: :mod:`mrpp_env.datasets.sources` (:func:`policy_rollout`, the
    states of an episode of any team policy with the env's expert labels;
    :func:`snapshot_builder` + :func:`team_record`, one stored state;
    :func:`world_snapshots`) and :mod:`mrpp_env.datasets.writer`
    (:func:`write_snapshot_shard` / :func:`reuse_shard`, one shard and its manifest
    entry, resume; :func:`open_dataset_folder` / :func:`finish_manifest`, the
    manifest's lifecycle above).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mrpp_env.config import EnvConfig
from mrpp_env.datasets.families import DATASETS, dataset_config
from mrpp_env.datasets.shards import FORMAT_VERSION
from mrpp_env.datasets.sources import (
    SOURCES,
    world_snapshots,
)
from mrpp_env.datasets.writer import (
    SPLITS,
    finish_manifest,
    open_dataset_folder,
    reuse_shard,
    write_snapshot_shard,
)
from mrpp_env.processes import end_with_parent

__all__ = [
    "DATASETS",
    "SPLIT_CYCLE",
    "GenerationSummary",
    "ShardTask",
    "build_shard",
    "generate_dataset",
    "plan_shards",
    "world_rng",
]

SPLIT_CYCLE: tuple[str, ...] = ("train", "train", "train", "test", "val")
"""World ``w``'s split is ``SPLIT_CYCLE[w % 5]`` (module docstring, "Splits")."""


@dataclass(frozen=True)
class ShardTask:
    """One shard of the plan: consecutive worlds of one split and their snapshot counts."""

    split: str
    index: int
    worlds: tuple[int, ...]
    counts: tuple[int, ...]

    @property
    def filename(self) -> str:
        return f"{self.split}-{self.index:05d}.shard"

    @property
    def snapshots(self) -> int:
        return sum(self.counts)


def plan_shards(
    snapshots: int, snapshots_per_world: int, snapshots_per_shard: int
) -> list[ShardTask]:
    """Assign worlds to splits and shards (see the module docstring)."""
    for name, value in (
        ("snapshots", snapshots),
        ("snapshots_per_world", snapshots_per_world),
        ("snapshots_per_shard", snapshots_per_shard),
    ):
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    n_worlds = -(-snapshots // snapshots_per_world)
    counts = [snapshots_per_world] * n_worlds
    counts[-1] = snapshots - snapshots_per_world * (n_worlds - 1)
    worlds_per_shard = max(1, snapshots_per_shard // snapshots_per_world)
    tasks = []
    for split in SPLITS:
        members = [w for w in range(n_worlds) if SPLIT_CYCLE[w % len(SPLIT_CYCLE)] == split]
        for index, start in enumerate(range(0, len(members), worlds_per_shard)):
            chunk = tuple(members[start : start + worlds_per_shard])
            tasks.append(ShardTask(split, index, chunk, tuple(counts[w] for w in chunk)))
    return tasks


def world_rng(seed: int, dataset: str, world: int) -> np.random.Generator:
    """The generator of world ``world`` of ``dataset`` for ``seed``."""
    return np.random.default_rng([seed, DATASETS[dataset].stream, world])


@dataclass(frozen=True)
class _Job:
    task: ShardTask
    config: EnvConfig
    dataset: str
    source: str
    seed: int
    out: Path


def _shard_meta(job: _Job) -> dict[str, Any]:
    t = job.task
    return {
        "dataset": job.dataset,
        "source": job.source,
        "seed": job.seed,
        "split": t.split,
        "index": t.index,
        "worlds": list(t.worlds),
        "counts": list(t.counts),
        "config": job.config.to_dict(),
    }


def build_shard(job: _Job) -> dict[str, Any]:
    """Generate and write one shard; returns its manifest entry."""
    worlds = []
    for world, count in zip(job.task.worlds, job.task.counts):
        obstacles, records = world_snapshots(
            job.config, job.source, count, world_rng(job.seed, job.dataset, world)
        )
        worlds.append((world, obstacles, records))
    return write_snapshot_shard(
        job.out / job.task.filename,
        job.config,
        job.task.split,
        job.task.index,
        worlds,
        _shard_meta(job),
    )


def _reuse(job: _Job) -> dict[str, Any] | None:
    """The manifest entry of an existing valid shard for ``job``, else ``None``."""
    t = job.task
    return reuse_shard(job.out / t.filename, t.split, t.index, job.config, _shard_meta(job))


def _plan_record(
    dataset: str,
    source: str,
    seed: int,
    snapshots: int,
    per_world: int,
    per_shard: int,
    config: EnvConfig,
) -> dict[str, Any]:
    return {
        "format_version": FORMAT_VERSION,
        "dataset": dataset,
        "source": source,
        "seed": seed,
        "snapshots": snapshots,
        "snapshots_per_world": per_world,
        "snapshots_per_shard": per_shard,
        "config": config.to_dict(),
    }


@dataclass(frozen=True)
class GenerationSummary:
    """What one ``generate_dataset`` call did."""

    out: Path
    snapshots: int
    generated_snapshots: int
    reused_shards: int
    seconds: float
    bytes_total: int
    label_histogram: list[int]
    mean_degree: float

    @property
    def snapshots_per_second(self) -> float:
        return self.generated_snapshots / self.seconds if self.seconds > 0 else float("nan")

    @property
    def bytes_per_snapshot(self) -> float:
        return self.bytes_total / self.snapshots

    def lines(self) -> list[str]:
        hist = self.label_histogram
        total = max(1, sum(hist))
        labels = " ".join(f"{a}:{c / total:.1%}" for a, c in enumerate(hist))
        return [
            f"wrote {self.snapshots} snapshots to {self.out} "
            f"({self.generated_snapshots} generated now, {self.reused_shards} shards reused)",
            f"throughput {self.snapshots_per_second:.1f} snapshots/s over {self.seconds:.1f} s",
            f"size {self.bytes_per_snapshot / 1024:.2f} KiB/snapshot "
            f"({self.bytes_total / 2**20:.2f} MiB in all)",
            f"labels (0-7 directions, 8 stop) {labels}",
            f"mean neighbour degree {self.mean_degree:.2f}",
        ]


def generate_dataset(
    dataset: str,
    snapshots: int,
    out: str | os.PathLike,
    seed: int = 0,
    workers: int = 1,
    source: str = "snapshot",
    snapshots_per_world: int = 4,
    snapshots_per_shard: int = 256,
    base_config: EnvConfig | None = None,
    resume: bool = True,
    progress: bool = True,
) -> GenerationSummary:
    """Generate (or finish generating) data set ``dataset`` into folder ``out``.

    Args:
        dataset: one of :data:`DATASETS`.
        snapshots: total number of team snapshots.
        out: output folder (created).
        seed: master seed; the output is byte-identical for any ``workers``.
        workers: processes (1 = in this process).
        source: "snapshot" (fresh placements) or "rollout" (expert episodes).
        snapshots_per_world: snapshots drawn from each world.
        snapshots_per_shard: upper bound of snapshots per shard file.
        base_config: env parameters other than map type and placement.
        resume: reuse valid shards already in ``out``; with ``False`` every shard is
            regenerated.
        progress: show a tqdm bar.

    Raises:
        ValueError: bad arguments, or ``out`` holds a data set with other parameters,
            or shards without a manifest.
    """
    from tqdm.auto import tqdm

    config = dataset_config(dataset, base_config)
    if config.expert_knowledge != "full":
        raise ValueError(
            "base_config.expert_knowledge must be 'full' for a data set (its labels are "
            f"the global expert's), got {config.expert_knowledge!r}"
        )
    if source not in SOURCES:
        raise ValueError(f"source must be one of {SOURCES}, got {source!r}")
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    tasks = plan_shards(snapshots, snapshots_per_world, snapshots_per_shard)
    out = Path(out)
    plan = _plan_record(
        dataset, source, seed, snapshots, snapshots_per_world, snapshots_per_shard, config
    )
    open_dataset_folder(out, plan)

    jobs = [_Job(t, config, dataset, source, seed, out) for t in tasks]
    entries: dict[str, dict[str, Any]] = {}
    pending = []
    for job in jobs:
        entry = _reuse(job) if resume else None
        if entry is None:
            pending.append(job)
        else:
            entries[job.task.filename] = entry
    start = time.perf_counter()
    bar = tqdm(
        total=snapshots,
        initial=sum(e["snapshots"] for e in entries.values()),
        desc=f"generate {dataset}",
        unit="snap",
        disable=not progress,
    )
    if workers == 1 or len(pending) <= 1:
        results: Iterator[dict[str, Any]] = map(build_shard, pending)
        pool = None
    else:
        context = mp.get_context("fork" if os.name == "posix" else "spawn")
        pool = context.Pool(workers, initializer=end_with_parent, initargs=(os.getpid(),))
        results = pool.imap_unordered(build_shard, pending)
    try:
        for entry in results:
            entries[entry["file"]] = entry
            bar.update(entry["snapshots"])
    finally:
        if pool is not None:
            pool.terminate()
        bar.close()
    seconds = time.perf_counter() - start

    ordered = [entries[j.task.filename] for j in jobs]
    manifest = finish_manifest(out, plan, ordered)
    degree = np.asarray(manifest["degree_histogram"])
    labels = manifest["label_histogram"]
    return GenerationSummary(
        out=out,
        snapshots=snapshots,
        generated_snapshots=sum(j.task.snapshots for j in pending),
        reused_shards=len(jobs) - len(pending),
        seconds=seconds,
        bytes_total=sum(e["bytes"] for e in ordered),
        label_histogram=labels,
        mean_degree=float((degree * np.arange(len(degree))).sum() / max(1, degree.sum())),
    )
