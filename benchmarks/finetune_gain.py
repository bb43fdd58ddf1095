"""Does PPO fine-tuning improve a behaviour-cloned policy in closed loop?

Command (the README's figures; about 40 minutes on a 2-core CPU)::

    python benchmarks/finetune_gain.py --init geognn-pretrained --timesteps 8192 \\
        --test-maps 50 --out bench/finetune

1. ``mrpp_agents.rl.finetune`` from ``--init`` for ``--timesteps`` team steps on
   ``--map-type`` worlds (15 robots; :class:`~mrpp_agents.rl.FinetuneConfig` defaults
   otherwise: validation on 20 worlds of seed 1 every 2048 steps, best checkpoint kept).
   ``--lr``, ``--ent-coef`` and ``--advantages`` override those settings. Rerunning the
   command resumes an unfinished run.
2. Evaluates the BC policy and the fine-tuned run on the same ``--test-maps`` *test*
   worlds (seed ``--test-seed``, default 0, never used for checkpoint selection), inside
   the safe sequential execution, as ``mrpp evaluate`` does.
3. Prints both rows with 95 % bootstrap intervals over maps, and the paired difference
   (fine-tuned − BC, same maps in every resample: :func:`mrpp_env.metrics.
   paired_bootstrap_ci`); writes ``finetune_gain.json`` into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import torch

from mrpp_agents.checkpoint import LAST_FILE
from mrpp_agents.evaluate import evaluate
from mrpp_agents.rl.finetune import PROGRESS_FILE, FinetuneConfig, finetune
from mrpp_env.metrics import METRICS, paired_bootstrap_ci

REPORTED = ("success_rate", "flowtime_increase_success", "all_success_rate", "collisions_per_robot")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--init", default="geognn-pretrained")
    parser.add_argument("--timesteps", type=int, default=8192)
    parser.add_argument("--map-type", choices=["simple", "complex"], default="complex")
    parser.add_argument("--test-maps", type=int, default=50)
    parser.add_argument("--test-seed", type=int, default=0)
    parser.add_argument("--seed", type=int, default=0, help="fine-tuning seed")
    parser.add_argument("--lr", type=float, default=FinetuneConfig.learning_rate)
    parser.add_argument("--ent-coef", type=float, default=FinetuneConfig.ent_coef)
    parser.add_argument(
        "--advantages", choices=["robot", "team"], default=FinetuneConfig.advantages
    )
    parser.add_argument("--workers", type=int, default=2, help="evaluation processes")
    parser.add_argument("--out", type=Path, default=Path("bench/finetune"))
    args = parser.parse_args()

    run_dir = args.out / "run"
    state = run_dir / PROGRESS_FILE
    resume = state.is_file() and (run_dir / LAST_FILE).is_file()
    t0 = time.perf_counter()
    if not (resume and json.loads(state.read_text()).get("finished")):
        config = FinetuneConfig(
            timesteps=args.timesteps,
            map_type=args.map_type,
            seed=args.seed,
            learning_rate=args.lr,
            ent_coef=args.ent_coef,
            advantages=args.advantages,
        )
        # on resume the config is compared with the stored one: only --timesteps may change
        finetune(args.init, run_dir, config, resume=resume)
    train_seconds = time.perf_counter() - t0

    results = {}
    for name, spec in (("bc", args.init), ("finetuned", run_dir)):
        results[name] = evaluate(
            spec,
            map_type=args.map_type,
            maps=args.test_maps,
            seed=args.test_seed,
            workers=args.workers,
        )
    paired = {
        metric: paired_bootstrap_ci(
            results["bc"].records,
            results["finetuned"].records,
            METRICS[metric],
            seed=args.test_seed,
        )
        for metric in REPORTED
    }
    report = {
        "init": str(args.init),
        "timesteps": args.timesteps,
        "map_type": args.map_type,
        "test_maps": args.test_maps,
        "test_seed": args.test_seed,
        "seed": args.seed,
        "learning_rate": args.lr,
        "ent_coef": args.ent_coef,
        "advantages": args.advantages,
        "train_seconds": round(train_seconds, 1),
        "hardware": f"{platform.machine()}, {torch.get_num_threads()} torch threads",
        "versions": {"torch": torch.__version__, "python": platform.python_version()},
        "bc": results["bc"].summary,
        "finetuned": results["finetuned"].summary,
        "paired_difference": {
            m: {"value": d, "ci_low": lo, "ci_high": hi} for m, (d, lo, hi) in paired.items()
        },
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "finetune_gain.json").write_text(json.dumps(report, indent=1) + "\n")

    def cell(m: dict, scale: float) -> str:
        return f"{scale * m['value']:.3f} [{scale * m['ci_low']:.3f}, {scale * m['ci_high']:.3f}]"

    print(
        f"\n{args.init} → PPO {args.timesteps} team steps, lr {args.lr:g} "
        f"({train_seconds / 60:.1f} min), "
        f"{args.test_maps} {args.map_type} test worlds (seed {args.test_seed})\n"
    )
    print("| metric | BC | fine-tuned | fine-tuned − BC (paired) |")
    print("|---|---|---|---|")
    for metric in REPORTED:
        scale = 100.0 if metric.startswith("flowtime") else 1.0
        label = metric + (" (%)" if scale == 100.0 else "")
        d, lo, hi = paired[metric]
        print(
            f"| {label} | {cell(results['bc'].summary[metric], scale)} | "
            f"{cell(results['finetuned'].summary[metric], scale)} | "
            f"{scale * d:+.3f} [{scale * lo:+.3f}, {scale * hi:+.3f}] |"
        )
    print(f"\nwrote {args.out / 'finetune_gain.json'}")


if __name__ == "__main__":
    main()
