"""Does communication help? The decisive comparison of issue 28, end to end.

Commands (``results/communication/``; the decision rule is in its ``REPORT.md``)::

    # the data set (resumable; ~7 min per 10,000 snapshots and core)
    python benchmarks/communication.py data --data data/walls-grid-10k
    # the 9 training runs (3 arms x 3 seeds; resumable: rerun to continue). Two shards
    # side by side on a 2-core machine, one thread each:
    python benchmarks/communication.py train --data data/walls-grid-10k \\
        --runs runs/communication --shard 0/2 &
    python benchmarks/communication.py train --data data/walls-grid-10k \\
        --runs runs/communication --shard 1/2
    # predictions, closed loop (every CNN and GeoGNN seed on the same 200 worlds), the
    # two-level bootstrap, the decision; cached in the run folders:
    python benchmarks/communication.py compare --data data/walls-grid-10k \\
        --runs runs/communication --out results/communication

The arms, the recipe (:class:`~mrpp_agents.bench.communication.CommunicationConfig`'s
defaults, changed only by the flags below) and the rule:
:mod:`mrpp_agents.bench.communication`. ``compare`` refuses a run made with another
recipe or data set, and works on the finished runs (the verdict is "undecided" below 3
seeds per arm). Output: ``OUT/comparison-{dataset}.json`` (everything, with the
command) and ``OUT/comparison-{dataset}.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys
from pathlib import Path

from mrpp_agents.bench.communication import CommunicationConfig, compare, train_runs
from mrpp_agents.bench.report.communication import render_communication
from mrpp_agents.runs.checkpoint import write_json_atomic, write_text_atomic


def _shard(text: str) -> tuple[int, int]:
    try:
        k, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--shard must be K/N, got {text!r}") from None
    return k, n


def _config(args: argparse.Namespace) -> CommunicationConfig:
    base = CommunicationConfig()
    given = {
        "seeds": tuple(args.seeds) if args.seeds else base.seeds,
        "epochs": args.epochs or base.epochs,
        "iterations": args.iterations or base.iterations,
        "eval_maps": args.eval_maps or base.eval_maps,
    }
    return dataclasses.replace(base, **given)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name in ("data", "train", "compare"):
        p = sub.add_parser(name)
        p.add_argument("--data", type=Path, required=True, help="data set folder")
        if name == "data":
            p.add_argument("--dataset", default="walls-grid")
            p.add_argument("--snapshots", type=int, default=10_000)
            p.add_argument("--seed", type=int, default=0)
            p.add_argument("--workers", type=int, default=1)
            continue
        p.add_argument("--runs", type=Path, required=True, help="folder of the run folders")
        p.add_argument("--seeds", type=int, nargs="+", help="training seeds (default 0 1 2)")
        p.add_argument("--epochs", type=int, help="epochs (default 30)")
        p.add_argument("--iterations", type=int, help="batches per epoch (default 100)")
        p.add_argument("--eval-maps", type=int, help="closed-loop worlds (default 200)")
        if name == "train":
            p.add_argument("--shard", type=_shard, default=(0, 1), help="K/N: runs K, K+N, ...")
            p.add_argument("--threads", type=int, default=1, help="torch threads per run")
        else:
            p.add_argument("--out", type=Path, required=True, help="results folder")
            p.add_argument("--no-closed-loop", action="store_true", help="open loop only")
    args = parser.parse_args(argv)

    if args.command == "data":
        from mrpp_env.datasets import generate_dataset

        generate_dataset(
            args.dataset, args.snapshots, args.data, seed=args.seed, workers=args.workers
        )
        return 0
    cfg = _config(args)
    if args.command == "train":
        train_runs(cfg, args.data, args.runs, shard=args.shard, threads=args.threads)
        return 0
    result = compare(cfg, args.data, args.runs, closed_loop=not args.no_closed_loop, progress=True)
    from mrpp_env.datasets import DatasetReader

    dataset = str(DatasetReader(args.data).manifest["dataset"])
    result["command"] = shlex.join(["python", "benchmarks/communication.py", *sys.argv[1:]])
    args.out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(result, args.out / f"comparison-{dataset}.json")
    text = render_communication(result, title=f"`{dataset}`")
    write_text_atomic(text, args.out / f"comparison-{dataset}.md")
    print(text)
    print(json.dumps(result["decision"], indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
