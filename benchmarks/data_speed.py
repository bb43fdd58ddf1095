"""Data pipeline speed: expert data set generation, storage size, torch loading.

Run (defaults shown; the default run takes about a minute or two on 2 CPU cores)::

    python benchmarks/data_speed.py [--snapshots 2000] [--workers 2] [--out DIR]
                                    [--loader-dataset complex-grid] [--json OUT]

For each of the 4 data set types it generates ``--snapshots`` team snapshots with
``--workers`` processes, after a small warm-up generation of the same type in this
process (numba compilation and caches are not timed; forked workers inherit them), and
reports the generation throughput (snapshots/s) and the storage cost (bytes per
snapshot, summed shard sizes from the manifest). Then, for ``--loader-dataset``, it times
one epoch of the train split through :func:`mrpp_agents.data.make_loader` (batch 16
teams, shard-block shuffle) with 0 and ``--workers`` loader workers, after an untimed
first epoch (worker start-up, which persistent workers pay once), and compares a batch's
loading time with one training step (forward + backward + Adam step) of a stand-in for
the paper's Mini-VGG encoder + action mapper on a real batch (16 teams of 15 robots,
(3, 40, 40) local maps). The stand-in is used until the policies (mrpp_agents) exist.

Targets printed: generation ≥ 100 snapshots/s on 2 workers, ≤ 16 KB (16 000 bytes)
per snapshot, loader faster than a training step. Without ``--out`` the data sets are
written to a temporary folder that is deleted at the end.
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
from pathlib import Path

import torch
from torch import nn

from mrpp_agents.data import make_loader
from mrpp_env.datasets import DATASETS, generate_dataset

GEN_TARGET = 100.0  # snapshots/s on 2 workers
SIZE_TARGET = 16_000  # bytes per snapshot
BATCH = 16  # team snapshots per batch (paper)


def mini_vgg_standin(channels=(32, 64, 128), features: int = 128, actions: int = 9) -> nn.Module:
    """Stand-in for the paper's Mini-VGG encoder + action mapper on (3, 40, 40) maps:
    3 × [Conv3x3-BN-ReLU-MaxPool2, Conv3x3-BN-ReLU], Linear → F, then
    Linear(F, F)-ReLU-Linear(F, 9)."""
    layers: list[nn.Module] = []
    c_in = 3
    for c in channels:
        layers += [
            nn.Conv2d(c_in, c, 3, padding=1),
            nn.BatchNorm2d(c),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(2),
            nn.Conv2d(c, c, 3, padding=1),
            nn.BatchNorm2d(c),
            nn.ReLU(inplace=True),
        ]
        c_in = c
    return nn.Sequential(
        *layers,
        nn.Flatten(),
        nn.LazyLinear(features),
        nn.Linear(features, features),
        nn.ReLU(inplace=True),
        nn.Linear(features, actions),
    )


def bench_generation(name: str, snapshots: int, workers: int, out: Path) -> dict:
    generate_dataset(name, 8, out / f"warmup-{name}", workers=1, progress=False, resume=False)
    summary = generate_dataset(
        name, snapshots, out / name, workers=workers, progress=False, resume=False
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


def bench_loader(root: Path, num_workers: int) -> dict:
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


def bench_train_step(root: Path, steps: int) -> dict:
    torch.manual_seed(0)
    batch = next(iter(make_loader(root, "train", batch_size=BATCH, shuffle=False)))
    model = mini_vgg_standin()
    model(batch.local_map[:2])  # materialise the lazy layer
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-3, weight_decay=1e-4)
    loss_fn = nn.CrossEntropyLoss()
    times = []
    for k in range(steps + 2):
        start = time.perf_counter()
        optimiser.zero_grad(set_to_none=True)
        loss = loss_fn(model(batch.local_map), batch.labels)
        loss.backward()
        optimiser.step()
        if k >= 2:  # two warm-up steps
            times.append(time.perf_counter() - start)
    return {
        "robots": batch.num_nodes,
        "teams": batch.num_teams,
        "parameters": sum(p.numel() for p in model.parameters()),
        "torch_threads": torch.get_num_threads(),
        "step_s": statistics.median(times),
        "steps": steps,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--snapshots", type=int, default=2000, help="snapshots per data set")
    parser.add_argument("--workers", type=int, default=2, help="generation / loader processes")
    parser.add_argument("--out", type=Path, default=None, help="keep the data sets here")
    parser.add_argument("--loader-dataset", default="complex-grid", choices=sorted(DATASETS))
    parser.add_argument("--steps", type=int, default=10, help="timed training steps")
    parser.add_argument("--json", type=Path, default=None, help="also write results here")
    args = parser.parse_args(argv)

    tmp = None
    if args.out is None:
        tmp = tempfile.TemporaryDirectory(prefix="mrpp-data-speed-")
        out = Path(tmp.name)
    else:
        out = args.out
        out.mkdir(parents=True, exist_ok=True)
    print(
        f"data_speed: {args.snapshots} snapshots per data set, {args.workers} workers, "
        f"{os.cpu_count()} CPUs, torch {torch.__version__}, python {platform.python_version()}"
    )
    results: dict = {"snapshots": args.snapshots, "workers": args.workers, "generation": []}
    try:
        print(f"\n== generation (workers={args.workers}, warm-up run excluded)")
        print(f"{'dataset':16s} {'snap/s':>8s} {'seconds':>8s} {'bytes/snap':>11s} {'shards':>6s}")
        for name in DATASETS:
            r = bench_generation(name, args.snapshots, args.workers, out)
            results["generation"].append(r)
            print(
                f"{name:16s} {r['snapshots_per_s']:8.1f} {r['seconds']:8.2f} "
                f"{r['bytes_per_snapshot']:11.0f} {r['shards']:6d}",
                flush=True,
            )

        root = out / args.loader_dataset
        print(f"\n== DataLoader ({args.loader_dataset} train split, batch {BATCH} teams)")
        results["loader"] = []
        for nw in sorted({0, args.workers}):
            r = bench_loader(root, nw)
            results["loader"].append(r)
            print(
                f"num_workers={nw}: {r['batches_per_s']:7.1f} batches/s "
                f"{r['snapshots_per_s']:8.1f} snapshots/s ({r['batches']} batches in "
                f"{r['seconds']:.2f} s; untimed first epoch {r['first_epoch_s']:.2f} s)",
                flush=True,
            )

        print("\n== training step of a Mini-VGG STAND-IN (until the mrpp_agents policies exist)")
        t = bench_train_step(root, args.steps)
        results["train_step"] = t
        print(
            f"forward+backward+Adam on {t['teams']} teams / {t['robots']} robots of "
            f"(3, 40, 40): {t['step_s'] * 1e3:.1f} ms/step median of {t['steps']} "
            f"({1 / t['step_s']:.2f} steps/s; {t['parameters']:,} parameters, "
            f"{t['torch_threads']} torch threads)"
        )

        print("\n== targets")
        checks = []
        for r in results["generation"]:
            checks.append(
                (
                    f"generation {r['dataset']}: {r['snapshots_per_s']:.1f} snapshots/s "
                    f">= {GEN_TARGET:.0f} on {args.workers} workers",
                    r["snapshots_per_s"] >= GEN_TARGET,
                )
            )
            checks.append(
                (
                    f"size {r['dataset']}: {r['bytes_per_snapshot']:.0f} B/snapshot "
                    f"<= {SIZE_TARGET}",
                    r["bytes_per_snapshot"] <= SIZE_TARGET,
                )
            )
        for r in results["loader"]:
            load_ms = 1e3 / r["batches_per_s"]
            checks.append(
                (
                    f"loader num_workers={r['num_workers']}: {load_ms:.1f} ms/batch < "
                    f"training step {t['step_s'] * 1e3:.1f} ms "
                    f"({t['step_s'] * r['batches_per_s']:.1f}x headroom)",
                    load_ms < t["step_s"] * 1e3,
                )
            )
        for text, ok in checks:
            print(f"[{'PASS' if ok else 'FAIL'}] {text}")
        results["targets"] = [{"check": text, "pass": ok} for text, ok in checks]
        print(
            "note: in training the loader workers share the CPUs with the training step; "
            "the comparison above runs them separately."
        )
        if args.json is not None:
            args.json.write_text(json.dumps(results, indent=1) + "\n")
            print(f"wrote {args.json}")
        return 0 if all(ok for _, ok in checks) else 1
    finally:
        if tmp is not None:
            tmp.cleanup()


if __name__ == "__main__":
    sys.exit(main())
