"""Why does PPO's training return fall? Controlled arms, compared world by world.

Command (issue 17's controlled experiments)::

    python benchmarks/rl_return_control.py --init geognn-pretrained --timesteps 6144 \\
        --seeds 0 1 2 --out bench/rl_control

Each *arm* is one :func:`mrpp_agents.rl.finetune` run from ``--init`` with the
:class:`~mrpp_agents.rl.FinetuneConfig` defaults except the arm's overrides
(:data:`ARMS`). The controls keep the actor fixed (``learning_rate=1e-12``,
``ent_coef=0``), so whatever their return does is how it is *measured*, not what PPO
*learns*:

``frozen``          control of ``default``: raw sampled actions, actor never moves
``default``         the shipped recipe
``shield-frozen``   control of ``shield``: rollouts inside the safe execution, frozen
``shield``          the recipe with ``shield_rollouts`` (:mod:`mrpp_agents.rl.shield`)

Validation is reduced to the step-0 check on one world (``eval_every`` beyond the
budget, ``eval_maps=1``) so the budget goes to rollouts. Three readings per run, all
from its ``episodes.csv`` (:mod:`mrpp_agents.rl.episodes`):

1. **SB3's curve**: ``rollout/ep_rew_mean``, the mean return of the last 100 episodes
   *to finish*, at its first and last log (what the README's falling figures were).
2. **Finish-order bias**: the return of the first 100 episodes to finish against that
   of the first 100 episodes to *start* (per env, by ordinal), and the mean return and
   length of episodes where every robot got home vs the rest.
3. **Per world**: arm − its control on the same episodes (same env, same ordinal =
   the same world, because the worlds do not depend on the policy), for the episodes
   of the second half of the run; mean with a 95 % bootstrap interval, for the return,
   the fraction of robots home and all-robots-home.

Writes ``<out>/rl_return_control.json``; rerunning resumes unfinished runs.
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

import numpy as np

from mrpp_agents.rl.episodes import EPISODES_FILE
from mrpp_agents.rl.finetune import PROGRESS_FILE, FinetuneConfig, finetune
from mrpp_agents.runs.checkpoint import LAST_FILE

FROZEN = {"learning_rate": 1e-12, "ent_coef": 0.0}
ARMS: dict[str, dict] = {
    "frozen": FROZEN,
    "default": {},
    "shield-frozen": {**FROZEN, "shield_rollouts": True},
    "shield": {"shield_rollouts": True},
}
"""Arm name → :class:`FinetuneConfig` overrides (module docstring)."""
CONTROL = {"default": "frozen", "shield": "shield-frozen"}
"""Arm → its frozen control."""
WINDOW = 100  # SB3's ep_info_buffer


def read_episodes(run_dir: Path) -> list[dict]:
    """``episodes.csv`` rows in finish order, numbers parsed."""
    with (run_dir / EPISODES_FILE).open() as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def sb3_curve(episodes: list[dict], rollout: int) -> tuple[float, float]:
    """``rollout/ep_rew_mean`` as SB3 computes it (mean of the last :data:`WINDOW`
    finished episodes) at the end of the first rollout (``rollout`` team steps) that
    finished an episode, and at the end of the run."""
    first_log = -(-episodes[0]["timesteps"] // rollout) * rollout
    early = [e["return"] for e in episodes if e["timesteps"] <= first_log][-WINDOW:]
    late = [e["return"] for e in episodes][-WINDOW:]
    return float(np.mean(early)), float(np.mean(late))


def finish_order_bias(episodes: list[dict]) -> dict:
    """Reading 2 of the module docstring."""
    by_start = sorted(episodes, key=lambda e: (e["episode"], e["env"]))
    home = [e for e in episodes if e["all_home"] > 0]
    rest = [e for e in episodes if e["all_home"] == 0]

    def mean(rows: list[dict], key: str) -> float | None:
        return float(np.mean([r[key] for r in rows])) if rows else None

    return {
        "first_finished_return": mean(episodes[:WINDOW], "return"),
        "first_started_return": mean(by_start[:WINDOW], "return"),
        "all_return": mean(episodes, "return"),
        "all_home_return": mean(home, "return"),
        "all_home_length": mean(home, "length"),
        "others_return": mean(rest, "return"),
        "others_length": mean(rest, "length"),
        "all_home_fraction": len(home) / len(episodes),
    }


def per_world(arm: list[dict], control: list[dict], samples: int = 2000) -> dict:
    """Reading 3: arm − control on the shared (env, ordinal) episodes of the second half."""
    key = {(e["env"], e["episode"]): e for e in control}
    pairs = [(e, key[(e["env"], e["episode"])]) for e in arm if (e["env"], e["episode"]) in key]
    cut = np.median([a["timesteps"] for a, _ in pairs]) if pairs else 0
    late = [(a, c) for a, c in pairs if a["timesteps"] >= cut]
    out: dict = {"episodes": len(late)}
    rng = np.random.default_rng(0)
    for name in ("return", "success_rate", "all_home"):
        diff = np.array([a[name] - c[name] for a, c in late])
        if not len(diff):
            out[name] = None
            continue
        boot = diff[rng.integers(0, len(diff), (samples, len(diff)))].mean(axis=1)
        lo, hi = np.quantile(boot, [0.025, 0.975])
        out[name] = [float(diff.mean()), float(lo), float(hi)]
    return out


def run_arm(init: str, out: Path, arm: str, seed: int, timesteps: int) -> dict:
    """One arm at one seed (resumed if unfinished); its readings 1 and 2."""
    run_dir = out / f"{arm}-s{seed}"
    config = FinetuneConfig(
        **ARMS[arm], seed=seed, timesteps=timesteps, eval_every=10 * timesteps, eval_maps=1
    )
    state = run_dir / PROGRESS_FILE
    resume = state.is_file() and (run_dir / LAST_FILE).is_file()
    t0 = time.perf_counter()
    if not (resume and json.loads(state.read_text()).get("finished")):
        finetune(init, run_dir, None if resume else config, resume=resume, progress=True)
    episodes = read_episodes(run_dir)
    first, last = sb3_curve(episodes, config.n_envs * config.n_steps)
    return {
        "arm": arm,
        "seed": seed,
        "overrides": ARMS[arm],
        "seconds": time.perf_counter() - t0,
        "episodes": len(episodes),
        "sb3_first": first,
        "sb3_last": last,
        "bias": finish_order_bias(episodes),
        "run_dir": str(run_dir),
    }


def _fmt(triple: list[float] | None, digits: int = 3) -> str:
    if triple is None:
        return "—"
    m, lo, hi = triple
    return f"{m:+.{digits}f} [{lo:+.{digits}f}, {hi:+.{digits}f}]"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--init", default="geognn-pretrained")
    parser.add_argument("--timesteps", type=int, default=6144)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--arms", nargs="+", choices=sorted(ARMS), default=list(ARMS))
    parser.add_argument("--out", type=Path, default=Path("bench/rl_control"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows = {
        (arm, seed): run_arm(args.init, args.out, arm, seed, args.timesteps)
        for seed in args.seeds
        for arm in args.arms
    }
    print("arm | seed | episodes | SB3 first → last | first 100 finished | first 100 started")
    print("--- | --- | --- | --- | --- | ---")
    for r in rows.values():
        b = r["bias"]
        print(
            f"{r['arm']} | {r['seed']} | {r['episodes']} | {r['sb3_first']:.1f} → "
            f"{r['sb3_last']:.1f} ({r['sb3_last'] - r['sb3_first']:+.1f}) | "
            f"{b['first_finished_return']:.1f} | {b['first_started_return']:.1f}"
        )
    comparisons = []
    for (arm, seed), r in rows.items():
        control = CONTROL.get(arm)
        if control is None or (control, seed) not in rows:
            continue
        diff = per_world(
            read_episodes(Path(r["run_dir"])),
            read_episodes(Path(rows[(control, seed)]["run_dir"])),
        )
        comparisons.append({"arm": arm, "control": control, "seed": seed, **diff})
    if comparisons:
        print(
            "\narm − control, same worlds, second half | seed | episodes | return | robots home | all home"
        )
        print("--- | --- | --- | --- | --- | ---")
        for c in comparisons:
            print(
                f"{c['arm']} − {c['control']} | {c['seed']} | {c['episodes']} | "
                f"{_fmt(c['return'], 1)} | {_fmt(c['success_rate'])} | {_fmt(c['all_home'])}"
            )
    report = {
        "init": args.init,
        "timesteps": args.timesteps,
        "runs": list(rows.values()),
        "comparisons": comparisons,
    }
    (args.out / "rl_return_control.json").write_text(json.dumps(report, indent=1))
    print(f"wrote {args.out / 'rl_return_control.json'}")


if __name__ == "__main__":
    main()
