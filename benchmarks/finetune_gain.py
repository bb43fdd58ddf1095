"""Does PPO fine-tuning improve a behaviour-cloned policy in closed loop? Paired, seeded.

Command (the README's figures)::

    python benchmarks/finetune_gain.py --init geognn-pretrained --seeds 0 1 2 \\
        --test-maps 200 --out bench/finetune_gain/geognn

1. For each ``--seeds`` entry, :func:`mrpp_agents.rl.finetune` from ``--init`` for
   ``--timesteps`` team steps on ``--map-type`` worlds, with the
   :class:`~mrpp_agents.rl.FinetuneConfig` defaults except the flags given
   (``--lr``, ``--ent-coef``, ``--advantages``, ``--shield-rollouts``,
   ``--eval-every``, ``--eval-maps``, and any field as ``--set FIELD=JSON``, e.g.
   ``--set clip_range=0.2 n_epochs=10``). Validation (seed 1 worlds) picks ``best.pt``;
   step 0 is BC, so a run that never beats BC on validation deploys BC (its
   ``eval_s<seed>.json`` is then a copy of BC's, not a repeated evaluation).
2. Evaluates BC once and every run's ``best.pt`` on the same ``--test-maps`` *test*
   worlds (seed ``--test-seed``, default 0, never used for selection), inside the safe
   sequential execution, as ``mrpp evaluate`` does. Evaluations are cached in
   ``--out`` (``eval_*.json``) so a rerun only does what is missing; unfinished
   fine-tuning runs resume.
3. Prints, per seed, both rows' metrics and the paired difference fine-tuned − BC (same
   maps in every resample: :func:`mrpp_env.metrics.paired_bootstrap_ci`), and the
   *recipe's* gain: the mean over seeds of the paired difference, with a two-level
   bootstrap (:func:`recipe_gain`: each resample draws the test maps, the same for BC and
   every seed, and the training seeds). Writes ``finetune_gain.json`` into ``--out``.

``--rerender`` recomputes the intervals of an existing ``--out``'s ``finetune_gain.json``
from its cached ``eval_*.json`` (no training, no evaluation; ``--bc-eval FILE`` names
BC's evaluation when ``--out`` has no ``eval_bc.json``; BC's summary must match the
report's) and rewrites it.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from dataclasses import fields
from pathlib import Path

import numpy as np
import torch

from mrpp_agents.bench.paired import closed_loop_difference
from mrpp_agents.evaluation.closed_loop import evaluate
from mrpp_agents.rl.finetune import PROGRESS_FILE, FinetuneConfig, finetune
from mrpp_agents.runs.checkpoint import LAST_FILE
from mrpp_env.metrics import METRICS, EpisodeRecord, paired_bootstrap_ci

REPORTED = ("success_rate", "all_success_rate", "flowtime_increase_success", "collisions_per_robot")
RECIPE_INTERVAL = (
    "95 % two-level bootstrap: test maps (shared by BC and every run) and the runs' "
    "training seeds, each with replacement; BC is one network"
)


def episode_records(per_map: list[dict], max_cycles: int) -> list[EpisodeRecord]:
    return [
        EpisodeRecord(
            reached=np.asarray(m["reached"], dtype=bool),
            path_length=np.asarray(m["path_length"], dtype=np.float64),
            expert_length=np.asarray(m["expert_length"], dtype=np.float64),
            collisions=np.asarray(m["collisions"], dtype=np.int64),
            reach_step=np.asarray(m["reach_step"], dtype=np.int64),
            steps=int(m["steps"]),
            max_cycles=max_cycles,
        )
        for m in per_map
    ]


def evaluated(spec: str | Path, path: Path, args: argparse.Namespace) -> dict:
    """The cached evaluation of ``spec`` (``EvaluationResult.to_json``), run if missing."""
    if path.is_file():
        return json.loads(path.read_text())
    result = evaluate(
        spec, map_type=args.map_type, maps=args.test_maps, seed=args.test_seed, workers=args.workers
    )
    data = {**result.to_json(), "max_cycles": result.records[0].max_cycles}
    path.write_text(json.dumps(data) + "\n")
    return data


def finetuned(args: argparse.Namespace, seed: int) -> tuple[Path, float]:
    """The run directory of ``seed`` (trained or resumed as needed) and its seconds."""
    run_dir = args.out / f"run-s{seed}"
    state = run_dir / PROGRESS_FILE
    resume = state.is_file() and (run_dir / LAST_FILE).is_file()
    t0 = time.perf_counter()
    if not (resume and json.loads(state.read_text()).get("finished")):
        config = FinetuneConfig(
            timesteps=args.timesteps,
            map_type=args.map_type,
            seed=seed,
            learning_rate=args.lr,
            ent_coef=args.ent_coef,
            advantages=args.advantages,
            shield_rollouts=args.shield_rollouts,
            eval_every=args.eval_every,
            eval_maps=args.eval_maps,
            **args.set,
        )
        finetune(args.init, run_dir, None if resume else config, resume=resume)
    return run_dir, time.perf_counter() - t0


FLAGGED_FIELDS = frozenset(
    {"timesteps", "map_type", "seed", "learning_rate", "ent_coef", "advantages"}
    | {"shield_rollouts", "eval_every", "eval_maps"}
)


def config_overrides(items: list[str]) -> dict:
    """``FIELD=JSON`` strings as a dict (e.g. ``["n_epochs=10", "target_kl=null"]``);
    unknown fields and bad values fail in :class:`FinetuneConfig` with its own message."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise SystemExit(f"--set needs FIELD=JSON, got {item!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError as err:
            raise SystemExit(f"--set {key}: {value!r} is not JSON ({err})") from None
    unknown = sorted(set(out) - {f.name for f in fields(FinetuneConfig)})
    if unknown:
        raise SystemExit(f"--set: FinetuneConfig has no field(s) {unknown}")
    flagged = sorted(set(out) & FLAGGED_FIELDS)
    if flagged:
        raise SystemExit(f"--set: {flagged} have their own flags (or are set per seed)")
    return out


def recipe_gain(
    bc: list[EpisodeRecord], runs: list[list[EpisodeRecord]], samples: int = 1000
) -> dict[str, tuple[float, float, float]]:
    """``{metric: (value, ci_low, ci_high)}`` of the recipe's gain for every metric of
    :func:`mrpp_agents.bench.paired.closed_loop_difference`: the mean over the runs (one
    per training seed) of ``metric(run) − metric(bc)``, with its two-level bootstrap —
    each resample draws the test maps (the same for BC and every run) and the runs'
    seeds, with replacement (BC is one network, so its side has one seed; generator
    seed 0). The interval so covers the spread between training seeds, not only the
    test sample."""
    diff = closed_loop_difference([bc], runs, samples=samples, seed=0)
    return {m: (d["value"], d["ci_low"], d["ci_high"]) for m, d in diff.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--init", default="geognn-pretrained")
    parser.add_argument("--timesteps", type=int, default=FinetuneConfig.timesteps)
    parser.add_argument("--map-type", choices=["simple", "complex"], default="complex")
    parser.add_argument("--test-maps", type=int, default=200)
    parser.add_argument("--test-seed", type=int, default=0)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--lr", type=float, default=FinetuneConfig.learning_rate)
    parser.add_argument("--ent-coef", type=float, default=FinetuneConfig.ent_coef)
    parser.add_argument(
        "--advantages", choices=["robot", "team"], default=FinetuneConfig.advantages
    )
    parser.add_argument(
        "--shield-rollouts",
        choices=["auto", "on", "off"],
        default="auto",
        help="auto: FinetuneConfig's default (on with robot advantages)",
    )
    parser.add_argument("--eval-every", type=int, default=FinetuneConfig.eval_every)
    parser.add_argument("--eval-maps", type=int, default=FinetuneConfig.eval_maps)
    parser.add_argument(
        "--set",
        nargs="*",
        default=[],
        metavar="FIELD=JSON",
        help="other FinetuneConfig fields, e.g. clip_range=0.2 target_kl=null",
    )
    parser.add_argument("--workers", type=int, default=2, help="evaluation processes")
    parser.add_argument("--out", type=Path, default=Path("bench/finetune_gain"))
    parser.add_argument(
        "--rerender",
        action="store_true",
        help="only recompute --out's finetune_gain.json intervals from its eval files",
    )
    parser.add_argument("--bc-eval", type=Path, help="with --rerender: BC's eval file")
    args = parser.parse_args()
    if args.rerender:
        print_report(rerender(args.out, args.bc_eval))
        return
    shield = {"auto": None, "on": True, "off": False}[args.shield_rollouts]
    # (resolved as the run's config.json will store it)
    args.shield_rollouts = FinetuneConfig(
        advantages=args.advantages, shield_rollouts=shield
    ).shield_rollouts
    args.set = config_overrides(args.set)
    args.out.mkdir(parents=True, exist_ok=True)

    bc = evaluated(args.init, args.out / "eval_bc.json", args)
    bc_records = episode_records(bc["per_map"], bc["max_cycles"])
    seeds = []
    for seed in args.seeds:
        run_dir, seconds = finetuned(args, seed)
        progress = json.loads((run_dir / PROGRESS_FILE).read_text())
        cached = args.out / f"eval_s{seed}.json"
        if (progress.get("best") or {}).get("timesteps") == 0 and not cached.is_file():
            # validation never beat step 0, so best.pt holds the BC weights
            cached.write_text(json.dumps(bc) + "\n")
        ft = evaluated(run_dir, cached, args)
        records = episode_records(ft["per_map"], ft["max_cycles"])
        paired = {
            m: paired_bootstrap_ci(bc_records, records, METRICS[m], seed=args.test_seed)
            for m in REPORTED
        }
        seeds.append(
            {
                "seed": seed,
                "run_dir": str(run_dir),
                "seconds_this_call": round(seconds, 1),
                "best": progress.get("best"),
                "finetuned": ft["summary"],
                "paired_difference": {m: list(v) for m, v in paired.items()},
                "_records": records,
            }
        )
    recipe = recipe_gain(bc_records, [s["_records"] for s in seeds])
    for s in seeds:
        del s["_records"]
    report = {
        "init": str(args.init),
        "settings": {
            k: v
            for k, v in vars(args).items()
            if k not in ("out", "workers", "rerender", "bc_eval")
        },
        "hardware": f"{platform.machine()}, {torch.get_num_threads()} torch threads",
        "versions": {"torch": torch.__version__, "python": platform.python_version()},
        "bc": bc["summary"],
        "seeds": seeds,
        "recipe_gain": {m: list(recipe[m]) for m in REPORTED},
        "recipe_gain_interval": RECIPE_INTERVAL,
    }
    (args.out / "finetune_gain.json").write_text(json.dumps(report, indent=1) + "\n")
    print_report(report)
    print(f"\nwrote {args.out / 'finetune_gain.json'}")


def print_report(report: dict) -> None:
    """The per-seed and mean-of-seeds table of a ``finetune_gain.json`` report."""
    settings = report["settings"]

    def interval(triple, metric: str) -> str:
        k = 100.0 if metric.startswith("flowtime") else 1.0
        return f"{k * triple[0]:+.3f} [{k * triple[1]:+.3f}, {k * triple[2]:+.3f}]"

    print(
        f"\n{report['init']} → PPO {settings['timesteps']} team steps (shield_rollouts="
        f"{settings['shield_rollouts']}), {settings['test_maps']} {settings['map_type']} test "
        f"worlds (seed {settings['test_seed']}); BC: "
        + ", ".join(f"{m} {report['bc'][m]['value']:.3f}" for m in REPORTED)
    )
    print("\n| seed | best at step | " + " | ".join(f"Δ {m}" for m in REPORTED) + " |")
    print("|---" * (len(REPORTED) + 2) + "|")
    for s in report["seeds"]:
        best = (s["best"] or {}).get("timesteps", "—")
        cells = " | ".join(interval(s["paired_difference"][m], m) for m in REPORTED)
        print(f"| {s['seed']} | {best} | {cells} |")
    cells = " | ".join(interval(report["recipe_gain"][m], m) for m in REPORTED)
    print(f"| mean of {len(report['seeds'])} seeds | | {cells} |")


def rerender(out: Path, bc_eval: Path | None) -> dict:
    """``out/finetune_gain.json`` with its recipe gain recomputed from the cached
    evaluations (``eval_bc.json`` or ``bc_eval``, and ``eval_s<seed>.json``), rewritten.

    Raises:
        SystemExit: when BC's evaluation is not the report's (its summary differs, or
            the per-seed paired differences it gives are not the stored ones).
    """
    path = out / "finetune_gain.json"
    report = json.loads(path.read_text())
    bc_path = bc_eval if bc_eval is not None else out / "eval_bc.json"
    bc = json.loads(bc_path.read_text())
    if bc["summary"] != report["bc"]:
        raise SystemExit(f"{bc_path}: BC summary differs from {path}'s 'bc'")
    bc_records = episode_records(bc["per_map"], bc["max_cycles"])
    runs = []
    test_seed = report["settings"]["test_seed"]
    for s in report["seeds"]:
        ft = json.loads((out / f"eval_s{s['seed']}.json").read_text())
        records = episode_records(ft["per_map"], ft["max_cycles"])
        for m in REPORTED:
            got = list(paired_bootstrap_ci(bc_records, records, METRICS[m], seed=test_seed))
            if got != s["paired_difference"][m]:
                raise SystemExit(
                    f"{bc_path} with eval_s{s['seed']}.json does not reproduce {path}'s "
                    f"paired {m} {s['paired_difference'][m]} (got {got})"
                )
        runs.append(records)
    recipe = recipe_gain(bc_records, runs)
    report["recipe_gain"] = {m: list(recipe[m]) for m in REPORTED}
    report["recipe_gain_interval"] = RECIPE_INTERVAL
    path.write_text(json.dumps(report, indent=1) + "\n")
    return report


if __name__ == "__main__":
    main()
