"""Does DAgger (closed-loop imitation with the online expert) beat behaviour cloning?

Command (the README's table; ``results/dagger/``)::

    python benchmarks/dagger_gain.py --out bench/dagger --report results/dagger \\
        --snapshots 2000 --bc-epochs 4 --bc-iterations 60 \\
        --rounds 3 --episodes-per-round 8 --steps-per-round 80 --val-maps 10 \\
        --test-maps 200 --test-maps-safety-off 200 --workers 2

Every stage is skipped when its output is already there, so rerunning the command
resumes it (and re-reports from the cached evaluations).

1. Data: ``complex-random`` (``mrpp generate``, seed 0, ``--snapshots`` snapshots,
   3:1:1 train:test:val by world) into ``OUT/data``.
2. BC baselines: ``mrpp_agents.bc.train.train`` of each ``--models`` network (hops 2)
   for ``--bc-epochs`` x ``--bc-iterations`` Adam steps (batch 16, lr 1e-3, seed 0) into
   ``OUT/bc-{model}``; ``best.pt`` = best validation accuracy.
3. DAgger: :func:`mrpp_agents.dagger.dagger` from each BC run on the same data
   (``--rounds`` rounds of ``--episodes-per-round`` episodes, ``--steps-per-round``
   steps each, beta 0, collection inside the safety layer unless ``--collect-safety
   off``) into ``OUT/dagger-{model}`` (``-collect-off`` appended without safety);
   ``best.pt`` = best closed-loop validation SR over rounds 0..K (seed 1 worlds).
4. Test: the expert once, and every BC and DAgger policy with the safe sequential
   execution on and off, on the *same* ``--test-maps`` complex worlds (evaluation seed
   ``--test-seed`` 0; never used for any selection); each evaluation is cached in
   ``OUT/eval/*.json`` (``EvaluationResult.to_json``).
5. Report: SR, all-robots-home rate, flowtime increase of the robots that arrived (FT)
   and makespan of each policy with 95 % bootstrap intervals over maps, and DAgger - BC
   as a paired difference (:func:`mrpp_agents.bench.paired.closed_loop_difference`; one
   network per arm, so its two-level bootstrap is the paired one over maps), and the
   fraction of BC's SR gap to the expert that DAgger closes, ``(SR_dagger - SR_bc) /
   (SR_expert - SR_bc)``, with a paired bootstrap interval (the same resampled maps
   for all three). Target (the issue): at least half the gap with safety, more
   without it; reported as met / not met. Writes ``dagger_gain.json`` and
   ``dagger_gain.md`` into ``--report`` and copies each run's ``rounds.csv`` there.
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mrpp_agents.bc.config import TrainConfig
from mrpp_agents.bc.train import train
from mrpp_agents.bench.bootstrap import draw
from mrpp_agents.bench.paired import closed_loop_difference
from mrpp_agents.dagger import DATA_DIR, PROGRESS_FILE, ROUNDS_FILE, DaggerConfig, dagger
from mrpp_agents.evaluation.closed_loop import evaluate
from mrpp_agents.policies.registry import load_policy
from mrpp_agents.runs.checkpoint import LAST_FILE
from mrpp_env.datasets import generate_dataset
from mrpp_env.metrics import METRICS, EpisodeRecord, bootstrap_ci

REPORTED = ("success_rate", "all_success_rate", "flowtime_increase_success", "makespan")
LABELS = {
    "success_rate": "SR",
    "all_success_rate": "all home",
    "flowtime_increase_success": "FT (%)",
    "makespan": "makespan",
}
DATASET = "complex-random"
MAP_TYPE = "complex"
BOOTSTRAP = 1000


def _records(data: dict[str, Any], max_cycles: int) -> list[EpisodeRecord]:
    """``EpisodeRecord`` s back from ``EvaluationResult.to_json()["per_map"]``."""
    return [
        EpisodeRecord(
            reached=np.asarray(m["reached"], dtype=bool),
            path_length=np.asarray(m["path_length"], dtype=float),
            expert_length=np.asarray(m["expert_length"], dtype=float),
            collisions=np.asarray(m["collisions"], dtype=int),
            reach_step=np.asarray(m["reach_step"], dtype=int),
            steps=int(m["steps"]),
            max_cycles=max_cycles,
        )
        for m in data["per_map"]
    ]


def _evaluation(
    name: str, spec: Any, safety: bool, maps: int, args: argparse.Namespace, cache: Path
) -> dict[str, Any]:
    """The cached (or now computed) evaluation of ``spec`` on the first ``maps`` test
    worlds (world ``m`` does not depend on how many are evaluated, so a cache of more
    maps of the same seed serves too)."""
    path = cache / f"{name}-safety-{'on' if safety else 'off'}.json"
    if path.is_file():
        data = json.loads(path.read_text())
        if data["maps"] >= maps and (data["seed"], data["map_type"]) == (
            args.test_seed,
            MAP_TYPE,
        ):
            return data
    result = evaluate(
        spec,
        map_type=MAP_TYPE,
        maps=maps,
        seed=args.test_seed,
        safety=safety,
        workers=args.workers,
    )
    data = result.to_json()
    cache.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data) + "\n")
    return data


def _summary(records: list[EpisodeRecord], seed: int) -> dict[str, dict[str, float]]:
    """The reported metrics of ``records`` with 95 % bootstrap intervals over maps."""
    out = {}
    for metric in REPORTED:
        lo, hi = bootstrap_ci(records, METRICS[metric], samples=BOOTSTRAP, seed=seed)
        out[metric] = {"value": METRICS[metric](records), "ci_low": lo, "ci_high": hi}
    return out


def _rounds_of(run: Path) -> tuple[int, int]:
    """(the round ``best.pt`` holds, the last round) of a finished DAgger run."""
    progress = json.loads((run / PROGRESS_FILE).read_text())
    return int(progress["best"]["round"]), int(progress["rounds_done"])


def _same_weights(a: Path, b: Path) -> bool:
    """Whether two ``best.pt`` files hold the same tensors."""
    x, y = (torch.load(p, weights_only=True) for p in (a, b))
    return x.keys() == y.keys() and all(torch.equal(x[k], y[k]) for k in x)


def _gap_closed(expert, bc, dag, seed: int) -> tuple[float, float, float]:
    """``(SR_d - SR_b) / (SR_e - SR_b)`` and its paired percentile bootstrap interval."""
    sr = METRICS["success_rate"]

    def ratio(picks) -> float:
        e, b, d = (sr([r[i] for i in picks]) for r in (expert, bc, dag))
        return (d - b) / (e - b) if e - b > 1e-12 else float("nan")

    value = ratio(range(len(bc)))
    # one network per policy: the two-level draws with one seed each are map draws
    picks = draw(len(bc), 1, 1, BOOTSTRAP, seed).worlds
    draws = np.array([ratio(row) for row in picks])
    draws = draws[np.isfinite(draws)]
    if not len(draws):
        return value, float("nan"), float("nan")
    return value, float(np.percentile(draws, 2.5)), float(np.percentile(draws, 97.5))


LATE_STEP = 50
"""States at or after this env step count as "late" in the diagnostics (half the
100-step lifetime: by then the expert has brought 88 % of its teams home)."""
CROWDED_M = 0.9
"""A robot state is "crowded" when a live teammate is closer than this (2 radii + one
step: the safety layer may act on it)."""


def on_policy_diagnostics(folder: Path) -> dict[str, float]:
    """How the learner's own actions agree with the expert on the states it visited
    (one DAgger round's data set): exact and tie-aware (2 cm) accuracy and regret,
    overall, on late (step >= :data:`LATE_STEP`) and early states, on crowded and free
    states, and the share of late and crowded states; also how often the executed
    action (after the safety layer) was the label."""
    from mrpp_env.action_metrics import Predictions
    from mrpp_env.datasets.shards import read_shard

    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("learner", "executed", "label", "cost")}
    parts.update(late=[], crowded=[])
    for shard in sorted(folder.glob("train-*.shard")):
        arrays, _ = read_shard(shard)
        active = arrays["active"]
        pos = arrays["positions"]
        gap = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1)
        n = gap.shape[1]
        gap[:, np.arange(n), np.arange(n)] = np.inf
        gap = np.where(active[:, None, :], gap, np.inf).min(axis=-1)
        parts["learner"].append(arrays["learner_actions"][active])
        parts["executed"].append(arrays["executed_actions"][active])
        parts["label"].append(arrays["labels"][active])
        parts["cost"].append(arrays["costs"][active])
        parts["late"].append(np.broadcast_to(arrays["step"][:, None], active.shape)[active])
        parts["crowded"].append(gap[active] < CROWDED_M)
    learner, executed, label, cost, step, crowded = (
        np.concatenate(parts[k])
        for k in ("learner", "executed", "label", "cost", "late", "crowded")
    )
    late = step >= LATE_STEP
    hit = Predictions(
        learner.astype(int), label.astype(int), cost, np.zeros(len(label), dtype=int)
    ).per_robot()
    out = {"robot_states": int(len(label)), "late_share": float(late.mean())}
    out["crowded_share"] = float(crowded.mean())
    out["executed_is_label"] = float((executed == label).mean())
    for name, mask in (
        ("all", np.ones(len(label), dtype=bool)),
        ("early", ~late),
        ("late", late),
        ("free", ~crowded),
        ("crowded", crowded),
    ):
        for metric, values in hit.items():
            out[f"{metric}_{name}"] = float(values[mask].mean()) if mask.any() else float("nan")
    return out


def fit_on_rounds(nets: dict[str, tuple[Path, str]], folders: list[Path]) -> dict[str, Any]:
    """Accuracy of each network (``name -> (run dir, checkpoint file)``) on every
    round's states, overall and on early / late states: does training on the visited
    states fit them, and does the next policy generalise to its own new states?"""
    from mrpp_agents.bc.steps import forward as _forward
    from mrpp_agents.data.loading import make_loader
    from mrpp_agents.runs.checkpoint import load_network

    out: dict[str, Any] = {}
    for name, (run, which) in nets.items():
        net = load_network(run, which)
        net.eval()
        out[name] = {}
        for folder in folders:
            hits, late = [], []
            with torch.no_grad():
                for batch in make_loader(folder, "train", batch_size=32, shuffle=False):
                    logits = _forward(net, batch)
                    hits.append((logits.argmax(dim=1) == batch.labels).numpy())
                    late.append((batch.steps[batch.batch] >= LATE_STEP).numpy())
            hit, is_late = np.concatenate(hits), np.concatenate(late)
            out[name][folder.name] = {
                "accuracy_all": float(hit.mean()),
                "accuracy_early": float(hit[~is_late].mean()) if (~is_late).any() else None,
                "accuracy_late": float(hit[is_late].mean()) if is_late.any() else None,
            }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("bench/dagger"))
    parser.add_argument("--report", type=Path, default=Path("results/dagger"))
    parser.add_argument("--models", default="cnn,geognn")
    parser.add_argument("--snapshots", type=int, default=2000)
    parser.add_argument("--bc-epochs", type=int, default=4)
    parser.add_argument("--bc-iterations", type=int, default=60)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--episodes-per-round", type=int, default=8)
    parser.add_argument("--steps-per-round", type=int, default=80)
    parser.add_argument("--val-maps", type=int, default=10)
    parser.add_argument("--beta", default="0")
    parser.add_argument("--collect-safety", choices=("on", "off"), default="on")
    parser.add_argument("--test-maps", type=int, default=200)
    parser.add_argument(
        "--test-maps-safety-off",
        type=int,
        default=None,
        help="test worlds without the safety layer (default: --test-maps); the first "
        "ones of the same stream, so every comparison stays paired",
    )
    parser.add_argument("--test-seed", type=int, default=0)
    parser.add_argument(
        "--last",
        choices=("auto", "always", "never"),
        default="auto",
        help="also test the last round's network: auto = when best.pt is the init's",
    )
    parser.add_argument("--workers", type=int, default=2, help="processes")
    args = parser.parse_args()
    models = [m for m in args.models.split(",") if m]
    collect_safety = args.collect_safety == "on"
    out, started = args.out, time.perf_counter()
    seconds: dict[str, float] = {}

    # 1. data
    data = out / "data"
    t0 = time.perf_counter()
    generate_dataset(DATASET, args.snapshots, data, seed=0, workers=args.workers, progress=True)
    seconds["data"] = time.perf_counter() - t0

    runs: dict[str, dict[str, Path]] = {}
    for model in models:
        # 2. BC
        bc = out / f"bc-{model}"
        t0 = time.perf_counter()
        if not (bc / "test_metrics.json").is_file():
            config = TrainConfig(epochs=args.bc_epochs, iterations=args.bc_iterations, seed=0)
            train(model, data, bc, hops=2, config=config, resume=(bc / "last.pt").is_file())
        seconds[f"bc-{model}"] = time.perf_counter() - t0
        # 3. DAgger
        name = f"dagger-{model}" + ("" if collect_safety else "-collect-off")
        run = out / name
        t0 = time.perf_counter()
        progress = run / PROGRESS_FILE
        finished = progress.is_file() and json.loads(progress.read_text()).get("finished")
        if not finished:
            config = DaggerConfig(
                rounds=args.rounds,
                episodes_per_round=args.episodes_per_round,
                steps_per_round=args.steps_per_round,
                val_maps=args.val_maps,
                beta=args.beta,
                safety=collect_safety,
                workers=args.workers,
            )
            resume = (run / "last.pt").is_file()
            dagger(bc, data, run, None if resume else config, resume=resume)
        seconds[name] = time.perf_counter() - t0
        runs[model] = {"bc": bc, "dagger": run}

    # 4. test worlds
    cache = out / "eval"
    t0 = time.perf_counter()
    maps = {True: args.test_maps, False: args.test_maps_safety_off or args.test_maps}
    expert_json = _evaluation("expert", "expert", True, max(maps.values()), args, cache)
    max_cycles = 100  # the EnvConfig default the evaluation worlds use
    expert_all = _records(expert_json, max_cycles)
    evals: dict[tuple[str, str, bool], list[EpisodeRecord]] = {}
    variants: dict[str, list[tuple[str, str]]] = {}
    for model, paths in runs.items():
        best_round, last_round = _rounds_of(paths["dagger"])
        same = _same_weights(paths["bc"] / "best.pt", paths["dagger"] / "best.pt")
        variants[model] = [("dagger", f"DAgger best.pt (round {best_round})")]
        if args.last == "always" or (args.last == "auto" and same):
            variants[model].append(("dagger-last", f"DAgger last round ({last_round})"))
        for safety in (True, False):
            n = maps[safety]
            bc = _evaluation(paths["bc"].name, str(paths["bc"]), safety, n, args, cache)
            evals[model, "bc", safety] = _records(bc, max_cycles)
            if same:  # best.pt is the init's network: the same episodes, not re-run
                evals[model, "dagger", safety] = evals[model, "bc", safety]
            else:
                run = paths["dagger"]
                got = _evaluation(run.name, str(run), safety, n, args, cache)
                evals[model, "dagger", safety] = _records(got, max_cycles)
            if any(kind == "dagger-last" for kind, _ in variants[model]):
                last = load_policy(paths["dagger"], which=LAST_FILE)
                got = _evaluation(f"{paths['dagger'].name}-last", last, safety, n, args, cache)
                evals[model, "dagger-last", safety] = _records(got, max_cycles)
    seconds["test"] = time.perf_counter() - t0

    # 5. report
    cells: list[dict[str, Any]] = []
    for model in runs:
        for safety in (True, False):
            # every map that all policies of the row have (cached runs of more maps of the
            # same seed are used whole: world m does not depend on the number of maps)
            kinds = ["bc", *(kind for kind, _ in variants[model])]
            n = min(len(expert_all), *(len(evals[model, k, safety]) for k in kinds))
            bc_rec, expert = evals[model, "bc", safety][:n], expert_all[:n]
            cell: dict[str, Any] = {
                "model": model,
                "safety": safety,
                "maps": n,
                "expert": _summary(expert, args.test_seed),
                "bc": _summary(bc_rec, args.test_seed),
                "variants": [],
            }
            for kind, label in variants[model]:
                dag_rec = evals[model, kind, safety][:n]
                # one network per arm (training seed 0): the two-level bootstrap of
                # closed_loop_difference is then the paired bootstrap over maps
                paired = closed_loop_difference(
                    [bc_rec], [dag_rec], samples=BOOTSTRAP, seed=args.test_seed
                )
                gap = _gap_closed(expert, bc_rec, dag_rec, args.test_seed)
                cell["variants"].append(
                    {
                        "kind": kind,
                        "label": label,
                        "summary": _summary(dag_rec, args.test_seed),
                        "paired_difference": {m: paired[m] for m in REPORTED},
                        "gap_closed": {"value": gap[0], "ci_low": gap[1], "ci_high": gap[2]},
                    }
                )
            cells.append(cell)
    for cell in cells:
        for variant in cell["variants"]:
            closed = variant["gap_closed"]["value"]
            if cell["safety"]:
                variant["target"] = "at least 0.5"
                variant["target_met"] = bool(closed >= 0.5)
            else:
                on = next(c for c in cells if c["model"] == cell["model"] and c["safety"])
                same = next(v for v in on["variants"] if v["kind"] == variant["kind"])
                variant["target"] = "at least 0.5 and above the safety-on value"
                variant["target_met"] = bool(closed >= 0.5 and closed > same["gap_closed"]["value"])
    report = {
        "command": "python benchmarks/dagger_gain.py " + " ".join(_argv(args)),
        "dataset": DATASET,
        "map_type": MAP_TYPE,
        "test_maps": args.test_maps,
        "test_seed": args.test_seed,
        "settings": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "test_maps_safety_off": maps[False],
        "expert_safety_note": "the expert is never wrapped in the safety layer (mrpp evaluate)",
        "cells": cells,
        "rounds": {
            model: _read_rounds(paths["dagger"] / ROUNDS_FILE) for model, paths in runs.items()
        },
        "on_policy": {
            model: {
                folder.name: on_policy_diagnostics(folder)
                for folder in sorted((paths["dagger"] / DATA_DIR).glob("round-*"))
            }
            for model, paths in runs.items()
        },
        "fit": {
            model: fit_on_rounds(
                {
                    "bc": (paths["bc"], "best.pt"),
                    "dagger_best": (paths["dagger"], "best.pt"),
                    "dagger_last": (paths["dagger"], "last.pt"),
                },
                sorted((paths["dagger"] / DATA_DIR).glob("round-*")),
            )
            for model, paths in runs.items()
        },
        "seconds": {k: round(v, 1) for k, v in seconds.items()},
        "total_seconds": round(time.perf_counter() - started, 1),
        "hardware": f"{platform.machine()}, {torch.get_num_threads()} torch threads, "
        f"{args.workers} evaluation processes (2-core machine shared with other jobs)",
        "versions": {"torch": torch.__version__, "python": platform.python_version()},
    }
    args.report.mkdir(parents=True, exist_ok=True)
    (args.report / "dagger_gain.json").write_text(json.dumps(report, indent=1) + "\n")
    for paths in runs.values():
        shutil.copyfile(
            paths["dagger"] / ROUNDS_FILE, args.report / f"rounds-{paths['dagger'].name}.csv"
        )
    table = markdown(report)
    (args.report / "dagger_gain.md").write_text(table)
    print(table)
    print(f"wrote {args.report / 'dagger_gain.json'}, {args.report / 'dagger_gain.md'}")


def _argv(args: argparse.Namespace) -> list[str]:
    out = []
    for key, value in vars(args).items():
        out += [f"--{key.replace('_', '-')}", str(value)]
    return out


def _read_rounds(path: Path) -> list[dict[str, str]]:
    import csv

    return list(csv.DictReader(path.read_text().splitlines()))


def markdown(report: dict[str, Any]) -> str:
    """The README's tables of ``report``."""

    def scale(metric: str) -> float:
        return 100.0 if metric.startswith("flowtime") else 1.0

    def cell(m: dict[str, float], metric: str, signed: bool = False) -> str:
        s, f = scale(metric), "+.3f" if signed else ".3f"
        return f"{s * m['value']:{f}} [{s * m['ci_low']:{f}}, {s * m['ci_high']:{f}}]"

    lines = [
        f"{report['map_type']} test worlds of evaluation seed {report['test_seed']} (the "
        "first `maps` of them, the same for every policy of a row); 95 % bootstrap "
        "intervals over maps; DAgger − BC paired over maps. The expert is never wrapped "
        "in the safety layer.",
        "",
        "| model | safety | maps | metric | expert | BC | DAgger | which | DAgger − BC (paired) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for c in report["cells"]:
        for v in c["variants"]:
            for metric in REPORTED:
                lines.append(
                    f"| {c['model']} | {'on' if c['safety'] else 'off'} | {c['maps']} | "
                    f"{LABELS[metric]} | {cell(c['expert'][metric], metric)} | "
                    f"{cell(c['bc'][metric], metric)} | {cell(v['summary'][metric], metric)} | "
                    f"{v['label']} | {cell(v['paired_difference'][metric], metric, True)} |"
                )
    lines += [
        "",
        "| model | safety | DAgger | SR gap to the expert closed | target | met |",
        "|---|---|---|---|---|---|",
    ]
    for c in report["cells"]:
        for v in c["variants"]:
            lines.append(
                f"| {c['model']} | {'on' if c['safety'] else 'off'} | {v['label']} | "
                f"{cell(v['gap_closed'], 'success_rate', True)} | {v['target']} | "
                f"{'met' if v['target_met'] else 'not met'} |"
            )
    lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
