"""The ``mrpp`` command line.

``mrpp demo`` — the built-in default job: one episode of 15 expert-driven robots on a
generated world; prints the episode metrics and writes an animated GIF.

``mrpp generate --dataset NAME --snapshots N --out DIR [--seed S] [--workers K]
[--source snapshot|rollout]`` — an expert data set (:mod:`mrpp_env.datasets`); rerun the
same command to resume an interrupted run.

``mrpp dataset-stats DIR`` — label / neighbour / distance report of a data set.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path


def _demo(args: argparse.Namespace) -> int:
    import mrpp_env

    env = mrpp_env.parallel_env(
        render_mode="rgb_array",
        map_type=args.map_type,
        placement=args.placement,
        n_robots=args.robots,
        n_obstacles=args.obstacles,
    )
    metrics, path = mrpp_env.save_episode_gif(env, args.out, seed=args.seed, progress=True)
    print(json.dumps({"seed": args.seed, **metrics.as_dict()}, indent=2))
    print(f"wrote {path}")
    return 0


def _generate(args: argparse.Namespace) -> int:
    from mrpp_env.datasets import generate_dataset

    summary = generate_dataset(
        args.dataset,
        args.snapshots,
        args.out,
        seed=args.seed,
        workers=args.workers,
        source=args.source,
        snapshots_per_world=args.snapshots_per_world,
        snapshots_per_shard=args.snapshots_per_shard,
        resume=not args.no_resume,
        progress=True,
    )
    print("\n".join(summary.lines()))
    return 0


def _dataset_stats(args: argparse.Namespace) -> int:
    from mrpp_env.datasets.stats import write_report

    paths = write_report(args.dir)
    print(paths[1].read_text(), end="")
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mrpp", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="run one expert episode, print metrics, write a GIF")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--map-type", choices=["simple", "complex"], default="complex")
    demo.add_argument("--placement", choices=["random", "grid"], default="random")
    demo.add_argument("--robots", type=int, default=15)
    demo.add_argument("--obstacles", type=int, default=30)
    demo.add_argument("--out", default="mrpp_demo.gif", help="GIF path (default: %(default)s)")
    demo.set_defaults(func=_demo)

    from mrpp_env.datasets.generate import DATASETS, SOURCES

    gen = sub.add_parser("generate", help="generate an expert data set (resumable)")
    gen.add_argument("--dataset", required=True, choices=sorted(DATASETS))
    gen.add_argument("--snapshots", type=int, required=True, help="team snapshots in all")
    gen.add_argument("--out", type=Path, required=True, help="output folder")
    gen.add_argument("--seed", type=int, default=0)
    gen.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    gen.add_argument("--source", choices=SOURCES, default="snapshot")
    gen.add_argument("--snapshots-per-world", type=int, default=4)
    gen.add_argument("--snapshots-per-shard", type=int, default=256)
    gen.add_argument("--no-resume", action="store_true", help="regenerate every shard")
    gen.set_defaults(func=_generate)

    stats = sub.add_parser("dataset-stats", help="write stats.json/.md/.png of a data set")
    stats.add_argument("dir", type=Path)
    stats.set_defaults(func=_dataset_stats)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ValueError as error:  # bad configuration: one clear line, no traceback
        print(f"mrpp: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
