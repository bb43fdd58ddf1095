"""Does PPO's training return fall because of learning, or would it fall anyway?

Command (issue 17's first controlled experiment)::

    python benchmarks/rl_return_control.py --init geognn-pretrained --timesteps 6144 \\
        --seeds 0 1 --out bench/rl_control

Each *arm* is one :func:`mrpp_agents.rl.finetune` run from ``--init`` with the
:class:`~mrpp_agents.rl.FinetuneConfig` defaults except the arm's overrides:

``frozen``    ``learning_rate=1e-12`` and ``ent_coef=0``: the actor never moves (the
              control). If its return falls too, the fall is how the return is
              measured, not what PPO learns.
``default``   the shipped recipe.

Validation is reduced to the step-0 check on one world (``eval_every`` beyond the
budget, ``eval_maps=1``) so the budget goes to rollouts. The return curve is SB3's ``rollout/ep_rew_mean`` (the mean team return of the
last 100 finished episodes) read back from each run's TensorBoard log; the script also
reads ``rollout/ep_success_rate`` when present. Prints, per arm and seed, the first and
the last logged return and their change, and writes everything to
``<out>/rl_return_control.json``. Rerunning resumes unfinished runs.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from mrpp_agents.checkpoint import LAST_FILE
from mrpp_agents.rl.finetune import PROGRESS_FILE, FinetuneConfig, finetune

ARMS: dict[str, dict[str, float]] = {
    "frozen": {"learning_rate": 1e-12, "ent_coef": 0.0},
    "default": {},
}
"""Arm name → :class:`FinetuneConfig` overrides (module docstring)."""

CURVES = ("rollout/ep_rew_mean", "rollout/success_rate")


def read_curves(run_dir: Path) -> dict[str, list[tuple[int, float]]]:
    """``{tag: [(team step, value), ...]}`` of :data:`CURVES` from ``run_dir``'s
    TensorBoard events (every events file under ``tensorboard/``)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out: dict[str, list[tuple[int, float]]] = {}
    for events in sorted((run_dir / "tensorboard").rglob("events.out.tfevents.*")):
        acc = EventAccumulator(str(events))
        acc.Reload()
        for tag in CURVES:
            if tag in acc.Tags().get("scalars", []):
                out.setdefault(tag, []).extend((e.step, e.value) for e in acc.Scalars(tag))
    return {tag: sorted(set(points)) for tag, points in out.items()}


def run_arm(init: str, out: Path, arm: str, seed: int, timesteps: int) -> dict:
    """One arm at one seed: the run (resumed if unfinished) and its curves."""
    run_dir = out / f"{arm}-s{seed}"
    config = FinetuneConfig(
        **ARMS[arm], seed=seed, timesteps=timesteps, eval_every=10 * timesteps, eval_maps=1
    )
    state = run_dir / PROGRESS_FILE
    resume = state.is_file() and (run_dir / LAST_FILE).is_file()
    t0 = time.perf_counter()
    if not (resume and json.loads(state.read_text()).get("finished")):
        finetune(init, run_dir, None if resume else config, resume=resume, progress=True)
    curves = read_curves(run_dir)
    ret = curves.get(CURVES[0], [])
    return {
        "arm": arm,
        "seed": seed,
        "overrides": ARMS[arm],
        "seconds": time.perf_counter() - t0,
        "curves": curves,
        "first_return": ret[0][1] if ret else None,
        "last_return": ret[-1][1] if ret else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--init", default="geognn-pretrained")
    parser.add_argument("--timesteps", type=int, default=6144)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--arms", nargs="+", choices=sorted(ARMS), default=list(ARMS))
    parser.add_argument("--out", type=Path, default=Path("bench/rl_control"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows = [
        run_arm(args.init, args.out, arm, seed, args.timesteps)
        for arm in args.arms
        for seed in args.seeds
    ]
    print("arm | seed | first return | last return | change")
    print("--- | --- | --- | --- | ---")
    for r in rows:
        first, last = r["first_return"], r["last_return"]
        change = f"{last - first:+.1f}" if first is not None and last is not None else "—"
        print(f"{r['arm']} | {r['seed']} | {first} | {last} | {change}")
    report = {"init": args.init, "timesteps": args.timesteps, "rows": rows}
    (args.out / "rl_return_control.json").write_text(json.dumps(report, indent=1))
    print(f"wrote {args.out / 'rl_return_control.json'}")


if __name__ == "__main__":
    main()
