"""Data pipeline speed: expert data set generation, storage size, torch loading.

Command (the default run takes a minute or two on 2 CPU cores)::

    python benchmarks/data_speed.py [--snapshots 2000] [--workers 2] [--out DIR]
                                    [--loader-dataset complex-grid] [--steps 10] [--json OUT]

For each of the 4 data set types it generates ``--snapshots`` team snapshots (15-robot
teams, seed 0) with ``--workers`` processes, after a small warm-up generation of the same
type in this process (numba compilation and caches are not timed; forked workers inherit
them), and reports the generation throughput (snapshots/s) and the storage cost (bytes
per snapshot, summed shard sizes from the manifest). Then, for ``--loader-dataset``, it
times one epoch of the train split through :func:`mrpp_agents.data.loading.make_loader` (batch
16 teams, shard-block shuffle) with 0 and ``--workers`` loader workers, after an untimed
first epoch (worker start-up, which persistent workers pay once), and compares a batch's
loading time with one behaviour-cloning step (forward + backward + Adam) of the paper's
CNN policy (:class:`mrpp_agents.nn.PolicyNet` ``"cnn"``: Mini-VGG encoder and action
mapper, the cheapest of the five networks, so a loader faster than its step is faster
than every model's) on a real batch, median over ``--steps`` steps after two warm-ups.

Targets: generation ≥ 100 snapshots/s on 2 workers, ≤ 16 000 bytes per snapshot, loading
a batch faster than a training step. A missed target is reported as "not met" (exit 0);
on a loaded machine generation throughput drops well below the target. In training the
loader workers share the CPUs with the training step; here they run separately. Without
``--out`` the data sets are written to a temporary folder that is deleted at the end.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mrpp_agents.bench.speed.report import Figure, SpeedReport, Target, dumps_details
from mrpp_env._util.validation import check_choice, check_int
from mrpp_env.datasets import DATASETS, PAPER_DATASETS

GEN_TARGET = 100.0
"""Generation target, snapshots/s on 2 workers."""
SIZE_TARGET = 16_000
"""Storage target, bytes per snapshot."""
BATCH = 16
"""Team snapshots per batch (the paper's)."""
STEP_MODEL = "cnn"
"""The policy whose training step the loader is compared with."""


@dataclass(frozen=True)
class DataSpeedSettings:
    """What :func:`measure` runs (module docstring)."""

    snapshots: int = 2000
    workers: int = 2
    loader_dataset: str = "complex-grid"
    steps: int = 10
    seed: int = 0

    def __post_init__(self) -> None:
        owner = "DataSpeedSettings"
        check_int(owner, "snapshots", self.snapshots, 8)
        check_int(owner, "workers", self.workers, 1)
        check_int(owner, "steps", self.steps, 1)
        check_int(owner, "seed", self.seed, 0)
        check_choice(owner, "loader_dataset", self.loader_dataset, sorted(DATASETS))


def time_generation(name: str, snapshots: int, workers: int, seed: int, out: Path) -> dict:
    """Generate data set ``name`` into ``out / name`` after an untimed warm-up."""
    from mrpp_env.datasets import generate_dataset

    warm = out / f"warmup-{name}"
    generate_dataset(name, 8, warm, seed=seed, workers=1, progress=False, resume=False)
    summary = generate_dataset(
        name, snapshots, out / name, seed=seed, workers=workers, progress=False, resume=False
    )
    manifest = json.loads((out / name / "manifest.json").read_text())
    shard_bytes = sum(s["bytes"] for s in manifest["shards"])
    return {
        "dataset": name,
        "snapshots": snapshots,
        "seconds": summary.seconds,
        "snapshots_per_s": summary.snapshots_per_second,
        "bytes_per_snapshot": shard_bytes / manifest["snapshots"],
        "shards": len(manifest["shards"]),
    }


def time_loader(root: Path, num_workers: int) -> dict:
    """One timed epoch of ``root``'s train split after an untimed one."""
    from mrpp_agents.data.loading import make_loader

    loader = make_loader(root, "train", batch_size=BATCH, shuffle=True, num_workers=num_workers)
    start = time.perf_counter()
    for _ in loader:  # untimed epoch: worker start-up, first decodes
        pass
    first = time.perf_counter() - start
    batches = teams = 0
    start = time.perf_counter()
    for batch in loader:
        batches += 1
        teams += batch.num_teams
    seconds = time.perf_counter() - start
    del loader
    return {
        "num_workers": num_workers,
        "batches": batches,
        "first_epoch_s": first,
        "seconds": seconds,
        "batches_per_s": batches / seconds,
        "snapshots_per_s": teams / seconds,
    }


def time_train_step(root: Path, steps: int, seed: int) -> dict:
    """Median forward + backward + Adam step of :data:`STEP_MODEL` on one real batch."""
    import torch
    import torch.nn.functional as F

    from mrpp_agents.data.loading import make_loader
    from mrpp_agents.nn import PolicyNet

    torch.manual_seed(seed)
    batch = next(iter(make_loader(root, "train", batch_size=BATCH, shuffle=False)))
    net = PolicyNet(STEP_MODEL)
    optimiser = torch.optim.Adam(net.parameters(), lr=1e-3, weight_decay=1e-4)
    net.train()
    times = []
    for k in range(steps + 2):
        start = time.perf_counter()
        optimiser.zero_grad(set_to_none=True)
        logits = net(batch.local_map, batch.edge_index, batch.edge_attr)
        F.cross_entropy(logits, batch.labels).backward()
        optimiser.step()
        if k >= 2:  # two warm-up steps
            times.append(time.perf_counter() - start)
    return {
        "model": STEP_MODEL,
        "robots": batch.num_nodes,
        "teams": batch.num_teams,
        "parameters": net.num_parameters(),
        "torch_threads": torch.get_num_threads(),
        "step_s": statistics.median(times),
        "steps": steps,
    }


def measure(settings: DataSpeedSettings = DataSpeedSettings(), out: Path | None = None) -> dict:
    """Run the benchmark; returns its details (``generation``, ``loader``, ``train_step``).

    Args:
        settings: what to run.
        out: keep the generated data sets here (default: a temporary folder, deleted).
    """
    import torch

    tmp = tempfile.TemporaryDirectory(prefix="mrpp-data-speed-") if out is None else None
    root = Path(tmp.name) if tmp is not None else Path(out)
    root.mkdir(parents=True, exist_ok=True)
    details: dict[str, Any] = {
        "snapshots": settings.snapshots,
        "workers": settings.workers,
        "seed": settings.seed,
        "meta": {
            "cpus": os.cpu_count(),
            "torch": torch.__version__,
            "python": platform.python_version(),
        },
        "generation": [],
        "loader": [],
    }
    try:
        for name in sorted(PAPER_DATASETS):  # the walls family: dataset-stats times it
            r = time_generation(name, settings.snapshots, settings.workers, settings.seed, root)
            details["generation"].append(r)
            print(
                f"generation {name}: {r['snapshots_per_s']:.1f} snapshots/s, "
                f"{r['bytes_per_snapshot']:.0f} B/snapshot",
                flush=True,
            )
        loader_root = root / settings.loader_dataset
        for nw in sorted({0, settings.workers}):
            r = time_loader(loader_root, nw)
            details["loader"].append(r)
            print(f"loader num_workers={nw}: {1e3 / r['batches_per_s']:.1f} ms/batch", flush=True)
        details["loader_dataset"] = settings.loader_dataset
        details["train_step"] = time_train_step(loader_root, settings.steps, settings.seed)
    finally:
        if tmp is not None:
            tmp.cleanup()
    return details


def figures(details: dict[str, Any]) -> tuple[Figure, ...]:
    """Headline figures of ``details`` (also of the pre-report ``data_speed.py`` JSON,
    whose training step was a Mini-VGG stand-in of the CNN)."""
    workers = details.get("workers")
    out = [
        Figure(
            f"generation {r['dataset']}, {workers} workers",
            "snapshots/s",
            r["snapshots_per_s"],
            Target(">=", GEN_TARGET),
        )
        for r in details["generation"]
    ]
    out += [
        Figure(
            f"storage {r['dataset']}",
            "bytes/snapshot",
            r["bytes_per_snapshot"],
            Target("<=", SIZE_TARGET),
        )
        for r in details["generation"]
    ]
    step = details.get("train_step")
    step_ms = None if step is None else step["step_s"] * 1e3
    for r in details.get("loader", ()):
        target = None if step_ms is None else Target("<", step_ms)
        out.append(
            Figure(
                f"loader, num_workers={r['num_workers']}",
                "ms/batch",
                1e3 / r["batches_per_s"],
                target,
            )
        )
    if step is not None:
        model = step.get("model", "Mini-VGG stand-in")
        out.append(Figure(f"training step, {model}, {step['teams']} teams", "ms", step_ms))
    return tuple(out)


def report(details: dict[str, Any]) -> SpeedReport:
    notes = ("loader and training step measured separately (in training they share the CPUs)",)
    return SpeedReport("data", figures(details), dumps_details(details), notes)


def main(argv: Sequence[str] | None = None, prog: str | None = None) -> int:
    """Exit 0 whether or not the targets are met; 2 on bad arguments."""
    d = DataSpeedSettings()
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    parser.add_argument("--snapshots", type=int, default=d.snapshots, help="per data set")
    parser.add_argument(
        "--workers", type=int, default=d.workers, help="generation / loader processes"
    )
    parser.add_argument("--out", type=Path, default=None, help="keep the data sets here")
    parser.add_argument("--loader-dataset", default=d.loader_dataset, choices=sorted(DATASETS))
    parser.add_argument("--steps", type=int, default=d.steps, help="timed training steps")
    parser.add_argument("--seed", type=int, default=d.seed)
    parser.add_argument("--json", type=Path, default=None, help="write the report here")
    args = parser.parse_args(argv)
    try:
        settings = DataSpeedSettings(
            args.snapshots, args.workers, args.loader_dataset, args.steps, args.seed
        )
    except ValueError as error:
        parser.error(str(error))
    print(
        f"data_speed: {settings.snapshots} snapshots per data set, {settings.workers} "
        f"workers, {os.cpu_count()} CPUs",
        flush=True,
    )
    result = report(measure(settings, args.out))
    print("\n" + result.format_text())
    if args.json is not None:
        result.write_json(args.json)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main(prog="python -m mrpp_agents.bench.speed.data"))
