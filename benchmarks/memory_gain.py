"""Does the own-trail memory channel help a BC policy in closed loop? (issue 29, item 1)

The arms are BC runs of one recipe on two data sets that differ **only** in the trail
channel: the same rollout snapshots (same worlds, states and expert labels; checked
array by array below) generated once with ``--env trail_length=T`` and once without.
So "plain" is the control that removes only the memory. Commands (``run.sh`` of
``results/memory/REPORT.md``)::

    mrpp generate --dataset walls-grid --snapshots 10000 --seed 0 --source rollout \\
        --snapshots-per-world 16 --env trail_length=10 --out DATA_TRAIL
    mrpp generate --dataset walls-grid --snapshots 10000 --seed 0 --source rollout \\
        --snapshots-per-world 16 --out DATA_PLAIN
    mrpp train --model cnn --data DATA_TRAIL --out RUNS/cnn-trail-s0 --epochs 30 --iterations 100 \\
        --batch-size 16 --lr 1e-3 --amp off --channels-last on --threads 1 --augment d4 \\
        --option encoder_channels=[16,32,64] --seed 0          # and seeds 1, 2; DATA_PLAIN alike
    python benchmarks/memory_gain.py --trail-data DATA_TRAIL --plain-data DATA_PLAIN \\
        --trail RUNS/cnn-trail-s0 ... --plain RUNS/cnn-plain-s0 ... --maps 200 --out results/memory

Reports, trail − plain: open-loop test accuracy (the same test robots; two-level
bootstrap over the training seeds and test worlds), and in closed loop inside the safe
execution on the same ``--maps`` worlds of the data set's config (evaluation stream 0,
world identity checked) the success rate, all-robots-home rate, flowtime and makespan
with the same two-level interval; beside them each arm's revisit rate and the failure
anatomy (the share of failed robots that kept moving for >= 80 % of the episode: they
wandered; :mod:`mrpp_agents.bench.anatomy`) per seed. Closed-loop episodes and predictions are cached in the run folders.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from mrpp_agents.bench.anatomy import failure_anatomy
from mrpp_agents.bench.communication import ARMS, open_loop_predictions
from mrpp_agents.bench.episodes import episodes_cache_file, run_episodes
from mrpp_agents.bench.paired import closed_loop_difference, open_loop_difference
from mrpp_agents.runs.checkpoint import read_json
from mrpp_env.datasets import DatasetReader
from mrpp_env.metrics import summarize


def same_states(trail: Path, plain: Path) -> None:
    """Refuse two data sets that differ in anything but the ``trail`` array."""
    a, b = DatasetReader(trail), DatasetReader(plain)
    if a.config.replace(trail_length=0) != b.config:
        raise ValueError(f"{trail} and {plain}: env configs differ beyond trail_length")
    for split in ("train", "val", "test"):
        for ea, eb in zip(a.shards(split), b.shards(split), strict=True):
            da, db = a.load_shard(ea), b.load_shard(eb)
            for key in set(da) & set(db):
                if not np.array_equal(da[key], db[key], equal_nan=True):
                    raise ValueError(f"{trail} vs {plain}: {split} shard array {key!r} differs")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trail-data", required=True)
    parser.add_argument("--plain-data", required=True)
    parser.add_argument("--trail", nargs="+", required=True)
    parser.add_argument("--plain", nargs="+", required=True)
    parser.add_argument("--maps", type=int, default=200)
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--no-closed-loop", action="store_true")
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    trail_data, plain_data = Path(args.trail_data), Path(args.plain_data)
    same_states(trail_data, plain_data)
    arms = {"trail": (trail_data, args.trail), "plain": (plain_data, args.plain)}
    preds = {
        arm: [open_loop_predictions(Path(r), data, ARMS["cnn"])[""] for r in runs]
        for arm, (data, runs) in arms.items()
    }
    result: dict = {
        "data": {"trail": str(trail_data), "plain": str(plain_data)},
        "trail_length": DatasetReader(trail_data).config.trail_length,
        "runs": {arm: runs for arm, (_, runs) in arms.items()},
        "open_loop": {
            "trail - plain": open_loop_difference(preds["plain"], preds["trail"], args.samples),
            "test_accuracy": {
                arm: [
                    read_json(Path(r) / "test_metrics.json", "test metrics")["test_accuracy"]
                    for r in runs
                ]
                for arm, (_, runs) in arms.items()
            },
        },
        "command": "python benchmarks/memory_gain.py " + " ".join(sys.argv[1:]),
    }
    if not args.no_closed_loop:
        episodes = {
            arm: [
                run_episodes(
                    r,
                    episodes_cache_file(DatasetReader(data).config, args.maps, 0),
                    DatasetReader(data).config,
                    args.maps,
                    0,
                    progress=True,
                )
                for r in runs
            ]
            for arm, (data, runs) in arms.items()
        }
        result["closed_loop"] = {
            "maps": args.maps,
            "trail - plain": closed_loop_difference(
                episodes["plain"], episodes["trail"], args.samples
            ),
            "per_seed": {
                arm: [failure_anatomy(e, DatasetReader(arms[arm][0]).config.l_step) for e in eps]
                for arm, eps in episodes.items()
            },
            "summary": {
                arm: [summarize(e)["success_rate"]["value"] for e in eps]
                for arm, eps in episodes.items()
            },
        }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "memory_gain.json").write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "runs"}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
