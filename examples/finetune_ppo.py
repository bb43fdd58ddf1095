"""Fine-tune the shipped GeoGNN BC policy with PPO, then compare it with BC on held-out worlds.

    python examples/finetune_ppo.py [--timesteps 512] [--robots 4] [--out DIR]

What it does:

1. :func:`mrpp_agents.rl.finetune` starts PPO (stable-baselines3) from the behaviour-cloned
   weights of ``geognn-pretrained`` and trains it on small teams (``--robots``) of
   :class:`mrpp_env.MRPPTeamEnv`. Along the way it validates the actor on
   ``--eval-maps`` worlds of validation seed 1 and keeps the best checkpoint. ``--out``
   ends up as a run directory (``config.json``, ``best.pt``, ``last.pt``,
   ``checksums.json``, ``eval.csv``, ...) that ``mrpp evaluate --policy DIR`` can load.
2. :func:`mrpp_agents.evaluation.closed_loop.evaluate` then runs the BC policy and the fine-tuned run
   directory on the same ``--eval-maps`` *test* worlds (seed 0, which neither training
   nor checkpoint selection ever saw), inside the safety layer. It prints success rate
   and flowtime increase side by side, each with a 95 % bootstrap interval over worlds.

The default budget (512 team steps: 2 teams x 64 steps per rollout) takes a minute or
two on 2 CPU cores. That shows how the pieces fit together, but it is too little to
expect a real improvement. For a proper run, use ``mrpp finetune`` with 20k+ steps.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from mrpp_agents.evaluation.closed_loop import evaluate
from mrpp_agents.rl import FinetuneConfig, finetune

INIT = "geognn-pretrained"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=512, help="team steps of PPO")
    parser.add_argument("--robots", type=int, default=4, help="team size (training and test)")
    parser.add_argument("--obstacles", type=int, default=10)
    parser.add_argument("--n-envs", type=int, default=2, help="teams per rollout")
    parser.add_argument("--n-steps", type=int, default=64, help="steps per team per rollout")
    parser.add_argument("--eval-maps", type=int, default=5, help="validation and test worlds")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help="run directory (default: temp)")
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="finetune_ppo_")) / "run"

    # 1. PPO from the BC weights: a small learning rate and a short critic warm-up keep
    #    the actor close to BC; validation on held-out worlds picks best.pt.
    rollout = args.n_envs * args.n_steps
    config = FinetuneConfig(
        timesteps=args.timesteps,
        n_envs=args.n_envs,
        n_steps=args.n_steps,
        batch_size=min(64, rollout),
        n_epochs=2,
        critic_warmup=1,
        env_overrides={"n_robots": args.robots, "n_obstacles": args.obstacles},
        eval_every=max(rollout, args.timesteps // 2),
        eval_maps=args.eval_maps,
        seed=args.seed,
    )
    result = finetune(INIT, out, config, progress=True)
    best = result["best"]
    print(f"fine-tuned {result['timesteps']} team steps into {out}")
    print(
        f"best validation checkpoint: step {best['timesteps']} "
        f"(success {best['success_rate']:.3f}; BC at step 0: "
        f"{result['baseline']['success_rate']:.3f})"
    )
    if best["timesteps"] == 0:
        print("(no validation beat BC in this budget, so best.pt still holds the BC weights)")

    # 2. BC vs fine-tuned on the same test worlds (paired comparison).
    test_config = config.env_config()
    rows = {}
    for name, policy in (("BC", INIT), ("fine-tuned", out)):
        evaluation = evaluate(
            policy,
            map_type=test_config.map_type,
            maps=args.eval_maps,
            seed=0,
            base_config=test_config,
            progress=False,
        )
        rows[name] = evaluation.summary

    print(f"\n{args.eval_maps} test worlds, {args.robots} robots, 95 % intervals over worlds")
    print(f"{'policy':<12} {'success rate':<26} {'flowtime increase (successful)':<30}")
    for name, summary in rows.items():
        sr = summary["success_rate"]
        ft = summary["flowtime_increase_success"]
        print(
            f"{name:<12} {sr['value']:.3f} [{sr['ci_low']:.3f}, {sr['ci_high']:.3f}]"
            f"{'':<6} {ft['value']:+.1%} [{ft['ci_low']:+.1%}, {ft['ci_high']:+.1%}]"
        )


if __name__ == "__main__":
    main()
