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
    are read from them). Observations (local maps included)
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
Building blocks for other writers of the same format
    (``mrpp_agents.dagger`` writes the states its policies visit with them):
    :func:`policy_rollout` (the states of an episode of any team policy, with the env's
    expert labels), :func:`snapshot_builder` + :func:`team_record` (one stored state),
    :func:`write_snapshot_shard` / :func:`reuse_shard` (one shard and its manifest
    entry; resume), :func:`open_dataset_folder` / :func:`finish_manifest` (the
    manifest's lifecycle above).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mrpp_env.config import EnvConfig
from mrpp_env.datasets.families import DATASETS, dataset_config
from mrpp_env.datasets.shards import (
    FORMAT_VERSION,
    ShardError,
    file_sha256,
    read_shard,
    write_shard,
)
from mrpp_env.env import MRPPParallelEnv
from mrpp_env.geometry import obstacle_segments, wall_segments
from mrpp_env.observation import ObservationBuilder
from mrpp_env.planner import expert_decisions
from mrpp_env.processes import end_with_parent
from mrpp_env.world import WorldGenerationError, generate_placement, generate_world_with_field

SOURCES: tuple[str, ...] = ("snapshot", "rollout")
SPLITS: tuple[str, ...] = ("train", "test", "val")
SPLIT_CYCLE: tuple[str, ...] = ("train", "train", "train", "test", "val")
MANIFEST = "manifest.json"
"""How often a pool worker checks that its parent is still alive (the portable path)."""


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


def rollout_record(
    config: EnvConfig,
    builder: ObservationBuilder,
    layout: Any,
    field: Any,
    state: Any,
    step: int,
) -> dict[str, np.ndarray]:
    """:func:`team_record` of one state of :func:`policy_rollout` in world ``layout``
    (its expert ``field``), with the expert's 9 action costs of every robot."""
    _, _, costs = expert_decisions(
        field, state.positions, np.arange(config.n_robots), layout.obstacles, config
    )
    return team_record(config, builder, layout.starts, state.positions, layout.goals,
                       state.active, state.labels, state.distance, costs, step)  # fmt: skip


def team_record(
    config: EnvConfig,
    builder: ObservationBuilder,
    starts: np.ndarray,
    positions: np.ndarray,
    goals: np.ndarray,
    active: np.ndarray,
    labels: np.ndarray,
    distance: np.ndarray,
    costs: np.ndarray,
    step: int,
) -> dict[str, np.ndarray]:
    """The arrays of one stored team state (the module's "Sample"), N robots.

    Args:
        config: the data set's env config.
        builder: :func:`snapshot_builder` of the world (senses lidar and line of sight).
        starts, positions, goals: (N, 2) metres.
        active: (N,) bool live robots.
        labels: (N,) expert actions; distance: (N,) metres; costs: (N, 9) metres.
        step: env step of the state.

    Rows of inactive robots hold zeros / -1 / nan.
    """
    n, rays = config.n_robots, config.lidar_rays
    ids = np.flatnonzero(active)
    lidar = np.zeros((n, rays), dtype=np.float32)
    visible = np.zeros((n, n), dtype=bool)
    lidar[ids], visible[ids] = builder.sense(positions, active, ids)
    return {
        "starts": np.asarray(starts, dtype=np.float64),
        "positions": np.asarray(positions, dtype=np.float64),
        "goals": np.asarray(goals, dtype=np.float64),
        "active": np.asarray(active, dtype=bool),
        "lidar": lidar,
        "visible": visible,
        "labels": np.where(active, labels, -1).astype(np.int8),
        "distance": np.where(active, distance, np.nan).astype(np.float32),
        "costs": np.where(active[:, None], costs, np.nan).astype(np.float32),
        "step": np.int32(step),
    }


def world_snapshots(
    config: EnvConfig, source: str, count: int, rng: np.random.Generator
) -> tuple[np.ndarray, list[dict[str, np.ndarray]]]:
    """The obstacles of one world and ``count`` snapshot records drawn from ``rng``.

    A world on which a later snapshot's placement cannot be made (every goal reachable
    from its start, :func:`mrpp_env.world.generate_placement`) is dropped and a new
    world is drawn from the same ``rng`` (deterministic; walled-in regions make this
    happen in cluttered families such as ``walls-*``), at most ``max_world_attempts``
    times."""
    for attempt in range(config.max_world_attempts):
        layout, field = generate_world_with_field(config, rng)
        try:
            return _world_records(config, source, count, rng, layout, field)
        except WorldGenerationError:
            if attempt + 1 == config.max_world_attempts:
                raise
    raise AssertionError("unreachable")


def snapshot_builder(config: EnvConfig, obstacles: np.ndarray) -> ObservationBuilder:
    """The sensor model of a world with ``obstacles`` (M, 5), as the env builds it (so a
    stored lidar re-assembles bit-exactly into the env's observations)."""
    edges = obstacle_segments(obstacles)
    return ObservationBuilder(
        config, np.concatenate([edges, wall_segments(config.arena_size)]), edges
    )


def _world_records(config, source, count, rng, layout, field):
    builder = snapshot_builder(config, layout.obstacles)
    n = config.n_robots
    everyone = np.ones(n, dtype=bool)
    records = []
    if source == "snapshot":
        for k in range(count):
            if k:
                layout, field = generate_placement(config, layout.obstacles, rng)
            labels, distance, costs = expert_decisions(
                field, layout.starts, np.arange(n), layout.obstacles, config
            )
            records.append(
                team_record(
                    config,
                    builder,
                    layout.starts,
                    layout.starts,
                    layout.goals,
                    everyone,
                    labels,
                    distance,
                    costs,
                    0,
                )
            )
        return layout.obstacles, records
    if source != "rollout":
        raise ValueError(f"source must be one of {SOURCES}, got {source!r}")
    states = list(policy_rollout(config, layout))
    picks = np.sort(rng.choice(len(states), size=count, replace=len(states) < count))
    for t in picks:
        records.append(rollout_record(config, builder, layout, field, states[t], int(t)))
    return layout.obstacles, records


@dataclass(frozen=True)
class RolloutState:
    """One state of an episode that still has a live robot (state ``step`` = after
    ``step`` team steps), as :func:`policy_rollout` yields it.

    Attributes:
        step: env step of the state.
        positions: (N, 2) float64 metres.
        active: (N,) bool live robots.
        labels: (N,) int64 the env's expert labels (``infos[a]["expert_action"]``), -1
            for finished robots.
        distance: (N,) float64 geodesic distance to goal in metres, nan for finished
            robots.
        field: the world's distance field (the expert's; for the action costs).
    """

    step: int
    positions: np.ndarray
    active: np.ndarray
    labels: np.ndarray
    distance: np.ndarray
    field: Any


def policy_rollout(
    config: EnvConfig, layout, policy: Callable[[dict, dict], dict] | None = None
) -> Iterator[RolloutState]:
    """Every state of one episode on ``layout`` that still has a live robot.

    The env runs with expert labels on; each state is yielded *before* the team acts on
    it. ``policy`` is a team policy ``policy(observations, infos) -> {agent: action}``
    over the live agents (default: the expert, :func:`mrpp_env.episode.expert_policy`),
    called once per state, after the state is yielded.
    """
    env = MRPPParallelEnv(config.replace(expert_labels=True))
    observations, infos = env.reset(options={"layout": layout})
    n = config.n_robots
    while env.agents:
        active = np.zeros(n, dtype=bool)
        labels = np.full(n, -1, dtype=np.int64)
        distance = np.full(n, np.nan)
        for agent in env.agents:
            i = env.possible_agents.index(agent)
            active[i] = True
            labels[i] = infos[agent]["expert_action"]
            distance[i] = infos[agent]["distance_to_goal"]
        yield RolloutState(
            env.num_steps, env.positions, active, labels, distance, env.distance_field
        )
        live = env.agents
        if policy is None:
            actions = {a: infos[a]["expert_action"] for a in live}
        else:
            actions = policy({a: observations[a] for a in live}, {a: infos[a] for a in live})
        observations, _, _, _, infos = env.step(actions)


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


def _write_json(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, path)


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


def _refuse_orphan_shards(out: Path) -> None:
    """Refuse ``out`` when it holds shard files but no manifest (see the module docs)."""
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
    ``plan``, or that holds shards but no manifest (module docstring, "Storage"); writes
    ``{**plan, "complete": false}`` and deletes temporary files a killed writer left.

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
