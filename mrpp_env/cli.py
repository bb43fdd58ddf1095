"""The ``mrpp`` command line.

``mrpp demo`` — the built-in default job: one episode of 15 expert-driven robots on a
generated world; prints the episode metrics and writes an animated GIF.

``mrpp generate --dataset NAME --snapshots N --out DIR [--seed S] [--workers K]
[--source snapshot|rollout]`` — an expert data set (:mod:`mrpp_env.datasets`); rerun the
same command to resume an interrupted run.

``mrpp dataset-stats DIR`` — label / neighbour / distance report of a data set.

``mrpp train --model NAME --hops H --data DIR --out RUN`` — behaviour cloning
(:mod:`mrpp_agents.train`; needs torch, imported only by this command).

``mrpp evaluate --policy expert|RUN_DIR --map-type simple|complex --maps 500 --seed S``
— closed-loop evaluation with bootstrap intervals (:mod:`mrpp_agents.evaluate`).

``mrpp finetune --init RUN_DIR --timesteps N --out DIR [--device D]`` — PPO fine-tuning
of a BC policy (:mod:`mrpp_agents.rl.finetune`; needs stable-baselines3); the result is
a run directory that ``mrpp evaluate --policy DIR`` loads. ``--resume`` continues it.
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


def _option(text: str) -> tuple[str, object]:
    """``key=value`` with value read as JSON when it parses (numbers, bools), else str."""
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"--option must be key=value, got {text!r}")
    key, raw = text.split("=", 1)
    try:
        value = json.loads(raw)
    except ValueError:
        value = raw
    return key, value


def _train(args: argparse.Namespace) -> int:
    from mrpp_agents.train import TrainConfig, train

    config = TrainConfig(
        epochs=args.epochs,
        iterations=args.iterations,
        batch_size=args.batch_size,
        lr=args.lr,
        weight_decay=args.weight_decay,
        seed=args.seed,
        num_workers=args.workers,
        device=args.device,
    )
    result = train(
        args.model,
        args.data,
        args.out,
        hops=args.hops,
        config=config,
        model_options=dict(args.option),
        resume=args.resume,
    )
    print(json.dumps(result, indent=2))
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from mrpp_agents.evaluate import evaluate

    result = evaluate(
        args.policy,
        map_type=args.map_type,
        maps=args.maps,
        seed=args.seed,
        safety=args.safety == "on",
        workers=args.workers,
        gif=args.gif,
        out=args.out,
        device=args.device,
    )
    print(result.table())
    if args.out is not None:
        print(f"wrote {args.out / 'evaluation.json'}")
    return 0


def _finetune(args: argparse.Namespace) -> int:
    from mrpp_agents.rl.finetune import FinetuneConfig, finetune

    config = None
    if not args.resume:
        config = FinetuneConfig(
            timesteps=FinetuneConfig.timesteps if args.timesteps is None else args.timesteps,
            n_envs=args.n_envs,
            n_steps=args.n_steps,
            batch_size=args.batch_size,
            n_epochs=args.epochs,
            learning_rate=args.lr,
            ent_coef=args.ent_coef,
            freeze_encoder=not args.train_encoder,
            critic_warmup=args.critic_warmup,
            advantages=args.advantages,
            map_type=args.map_type,
            env_overrides=dict(args.env),
            eval_every=args.eval_every,
            eval_maps=args.eval_maps,
            eval_seed=args.eval_seed,
            safety=args.safety == "on",
            seed=args.seed,
            device=args.device,
        )
    result = finetune(args.init, args.out, config, resume=args.resume, timesteps=args.timesteps)
    keys = ("success_rate", "flowtime_increase_success", "timesteps")
    print(
        json.dumps(
            {
                "out": result["out"],
                "timesteps": result["timesteps"],
                **{
                    name: {k: result[name][k] for k in keys} if result[name] else None
                    for name in ("baseline", "best", "final")
                },
            },
            indent=2,
        )
    )
    return 0


def _bench(args: argparse.Namespace) -> int:
    from mrpp_agents.bench import run_bench

    results = run_bench(
        args.preset,
        only=[t for t in args.only.split(",") if t],
        backend=args.backend,
        ray_address=args.ray_address,
        out=args.out,
        workers=args.workers,
    )
    failed = [c["key"] for c in results["cells"] if c["status"] != "ok"]
    out = args.out or Path("bench") / args.preset
    print(
        f"{len(results['cells'])} cells, {len(failed)} failed; wrote {out}/results.json, tables.md"
    )
    for key in failed:
        print(f"  failed: {key}")
    return 1 if failed else 0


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

    tr = sub.add_parser("train", help="behaviour cloning of a policy on a data set")
    tr.add_argument("--model", required=True, help="cnn, graphsage, magat, ggnn or geognn")
    tr.add_argument("--hops", type=int, default=2)
    tr.add_argument("--data", type=Path, required=True, help="data set folder")
    tr.add_argument("--out", type=Path, required=True, help="run directory")
    tr.add_argument("--epochs", type=int, default=100)
    tr.add_argument("--iterations", type=int, default=1000, help="batches per epoch")
    tr.add_argument("--batch-size", type=int, default=16, help="team snapshots per batch")
    tr.add_argument("--lr", type=float, default=1e-3)
    tr.add_argument("--weight-decay", type=float, default=1e-4)
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--device", default="cpu", help="cpu or cuda[:i]")
    tr.add_argument("--workers", type=int, default=0, help="DataLoader workers")
    tr.add_argument("--resume", action="store_true", help="continue the run in --out")
    tr.add_argument(
        "--option",
        type=_option,
        action="append",
        default=[],
        help="model option key=value, e.g. edge_basis=rbf (repeatable)",
    )
    tr.set_defaults(func=_train)

    ev = sub.add_parser("evaluate", help="closed-loop evaluation on seeded worlds")
    ev.add_argument("--policy", required=True, help="'expert' or a run directory")
    ev.add_argument("--map-type", choices=["simple", "complex"], default="complex")
    ev.add_argument("--maps", type=int, default=500)
    ev.add_argument("--seed", type=int, default=0)
    ev.add_argument("--safety", choices=["on", "off"], default="on")
    ev.add_argument("--workers", type=int, default=1)
    ev.add_argument("--gif", type=int, default=0, help="write GIFs of the first N maps")
    ev.add_argument("--out", type=Path, default=None, help="folder for evaluation.json")
    ev.add_argument("--device", default="cpu")
    ev.set_defaults(func=_evaluate)

    ft = sub.add_parser("finetune", help="PPO fine-tuning of a BC policy (resumable)")
    ft.add_argument("--init", required=True, help="BC run directory or pretrained name")
    ft.add_argument(
        "--timesteps",
        type=int,
        default=None,
        help="team steps in all (default 20000; with --resume: a new total)",
    )
    ft.add_argument("--out", type=Path, required=True, help="output run directory")
    ft.add_argument("--device", default="cpu", help="cpu or cuda[:i]")
    ft.add_argument("--resume", action="store_true", help="continue the run in --out")
    ft.add_argument("--map-type", choices=["simple", "complex"], default="complex")
    ft.add_argument("--n-envs", type=int, default=4, help="teams per rollout")
    ft.add_argument("--n-steps", type=int, default=128, help="steps per team per rollout")
    ft.add_argument("--batch-size", type=int, default=64, help="team steps per minibatch")
    ft.add_argument("--epochs", type=int, default=4, help="PPO epochs per rollout")
    ft.add_argument("--lr", type=float, default=2e-4)
    ft.add_argument("--ent-coef", type=float, default=0.01)
    ft.add_argument("--critic-warmup", type=int, default=2, help="critic-only rollouts")
    ft.add_argument(
        "--advantages",
        choices=["robot", "team"],
        default="robot",
        help="per-robot credit (RobotPPO) or the team reward (PPO)",
    )
    ft.add_argument("--train-encoder", action="store_true", help="also train the CNN encoder")
    ft.add_argument("--eval-every", type=int, default=2048, help="team steps between validations")
    ft.add_argument("--eval-maps", type=int, default=20)
    ft.add_argument("--eval-seed", type=int, default=1, help="validation worlds' seed")
    ft.add_argument("--safety", choices=["on", "off"], default="on", help="for validation")
    ft.add_argument("--seed", type=int, default=0)
    ft.add_argument(
        "--env",
        type=_option,
        action="append",
        default=[],
        help="EnvConfig override key=value, e.g. n_robots=8 (repeatable)",
    )
    ft.set_defaults(func=_finetune)

    be = sub.add_parser("bench", help="regenerate the paper's tables (resumable)")
    be.add_argument("--preset", choices=["smoke", "quick", "paper"], default="smoke")
    be.add_argument("--only", default="table1,table2,table3,speed", help="comma-separated tables")
    be.add_argument("--backend", choices=["local", "ray"], default="local")
    be.add_argument("--ray-address", default=None, help="Ray cluster address (default: local)")
    be.add_argument("--out", type=Path, default=None, help="default bench/<preset>")
    be.add_argument("--workers", type=int, default=1, help="local processes per stage")
    be.set_defaults(func=_bench)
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
