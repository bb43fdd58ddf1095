"""The ``mrpp`` command line.

``mrpp demo`` — the built-in default job: one episode of 15 expert-driven robots on a
generated world; prints the episode metrics and writes an animated GIF.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence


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
