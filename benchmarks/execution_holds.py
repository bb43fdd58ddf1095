"""How often does the safe sequential execution hold a robot whose move was safe, and
do robots deadlock? (issue 29, item 3)

Commands (``results/execution/holds.json`` and the tables of
``results/execution/REPORT.md``; then the confirmation of the best loop variant on fresh
worlds, ``holds-seed1.json`` and ``confirm-seed1.md``)::

    PYTHONPATH=. OMP_NUM_THREADS=1 python benchmarks/execution_holds.py --maps 50 \
        --variants paper yield no-loops loop-window-1 loop-window-8
    PYTHONPATH=. OMP_NUM_THREADS=1 python benchmarks/execution_holds.py --maps 50 \
        --seed 1 --policies cnn-s0 geognn-s0 --variants paper loop-window-8

Runs each policy of ``--policies`` (default: the walls-grid runs ``cnn-s0`` and
``geognn-s0`` of ``--runs`` and the shipped ``cnn-pretrained`` / ``geognn-pretrained``)
inside :class:`~mrpp_agents.policies.safety.SafeSequentialPolicy`, once per execution
variant of ``--variants`` (:data:`VARIANTS`; ``paper`` is the layer's default, the
paper's rule, always run), on the first ``--maps`` evaluation worlds of ``--seed``
(default 0) of two world kinds:

* ``complex``: the default env, ``map_type="complex"``;
* ``walls``: the env config of the walls-grid data set (``--data``: 45 wall segments,
  grid placement) — the worlds the comparison of ``benchmarks/communication.py`` ran.

Every evaluation is :func:`mrpp_agents.evaluation.closed_loop.evaluate` in this one
process with one torch thread; its report (``EvaluationResult.to_json``, with the
layer's per-map ``execution`` counts) is cached under ``results/execution/cache/`` and
reused. Per (policy, worlds, variant) the JSON gives the success rate, the hold counters
of :mod:`mrpp_agents.policies.safety` as rates per robot decision, the deadlocks, and
which share of the robots that missed their goal they explain: deadlocked at the end,
held at least once although their move was safe, waited (rule 2 made them stop) at
least once, and wandered (covered >= 80 % of ``max_cycles · l_step``, as in
``benchmarks/failure_modes.py``). Every variant other than ``paper`` is compared with
``paper`` on the same worlds: candidate − paper with the paired bootstrap over worlds of
:func:`mrpp_agents.bench.paired.closed_loop_difference` per policy, and pooled over the
policies by :func:`pooled_difference` (per world the mean over policies of the paired
difference, bootstrap over worlds; the two-level bootstrap would resample the policies
as if they were seeds of one network, and they differ far more than seeds do).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

import mrpp_env
from mrpp_agents.bench.anatomy import WANDER
from mrpp_agents.bench.paired import closed_loop_difference, load_episodes
from mrpp_agents.evaluation.closed_loop import evaluate
from mrpp_agents.policies.deadlock import HOLD_COUNTS
from mrpp_agents.policies.registry import resolve_policy
from mrpp_agents.policies.safety import RULES, SafeSequentialPolicy

OUT = Path("results/execution")

VARIANTS: dict[str, dict[str, Any]] = {
    "paper": {},
    "rotate": {"priority": "rotate"},
    "yield": {"yield_after": 4},
    "no-loops": {"loops": False},
    "loop-window-1": {"loop_window": 1},
    "loop-window-8": {"loop_window": 8},
}
"""Execution variants: keyword arguments of :class:`SafeSequentialPolicy`."""

DEFAULT_POLICIES = ("cnn-s0", "geognn-s0", "cnn-pretrained", "geognn-pretrained")


def world_config(kind: str, data: Path) -> mrpp_env.EnvConfig:
    """The env config of a world kind (module docstring)."""
    if kind == "complex":
        return mrpp_env.EnvConfig(map_type="complex")
    if kind == "walls":
        from mrpp_env.datasets import DatasetReader

        return DatasetReader(data).config
    raise ValueError(f"execution_holds: unknown world kind {kind!r} (complex, walls)")


def policy_spec(name: str, runs: Path) -> str:
    """A run folder under ``runs`` when there is one, else the name (a shipped policy)."""
    return str(runs / name) if (runs / name).is_dir() else name


def run_one(
    name: str, spec: str, kind: str, config, variant: str, maps: int, seed: int = 0
) -> Path:
    """The cached report of one evaluation (computed when missing)."""
    tail = f"__seed{seed}" if seed else ""
    path = OUT / "cache" / f"{name}__{kind}__{variant}__{maps}{tail}.json"
    if path.exists():
        return path
    inner = resolve_policy(spec, config)
    wrapped = SafeSequentialPolicy(inner, config, **VARIANTS[variant])
    start = time.perf_counter()
    result = evaluate(
        wrapped,
        config.map_type,
        maps=maps,
        seed=seed,
        base_config=config,
        progress=False,
        threads=1,
    )
    report = result.to_json()
    report["spec"] = spec
    report["variant"] = {variant: VARIANTS[variant]}
    report["max_cycles"] = config.max_cycles
    report["seconds"] = time.perf_counter() - start
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report) + "\n")
    return path


def analyse(report: dict, l_step: float) -> dict[str, Any]:
    """Success, hold rates and what share of the failed robots they explain (with the
    same shares among the robots that reached their goal, for contrast)."""
    ex = report["execution"]
    per_map = report["per_map"]
    decisions = max(1, ex["decisions"])
    keys = ("deadlocked", "held_free", "waited", "wandered")
    rows = {
        side: dict.fromkeys((*keys, "robots", "held_free_steps", "live_steps"), 0)
        for side in ("failed", "reached")
    }
    longest = report["max_cycles"] * l_step
    for m in per_map:
        e = m["execution"]
        dead = {a for g in e["deadlocks"] for a in g["robots"]}
        for i, reached in enumerate(m["reached"]):
            agent = f"robot_{i}"
            row = rows["reached" if reached else "failed"]
            held = e["held_free_by_robot"].get(agent, 0)
            row["robots"] += 1
            row["held_free_steps"] += held
            row["live_steps"] += m["reach_step"][i] if reached else m["steps"]
            row["deadlocked"] += agent in dead
            row["held_free"] += held > 0
            row["waited"] += e["waiting_by_robot"].get(agent, 0) > 0
            row["wandered"] += m["path_length"][i] >= WANDER * longest

    def shares(row: dict[str, int]) -> dict[str, float]:
        n = max(1, row["robots"])
        return {k: row[k] / n for k in keys} | {
            "held_free_per_step": row["held_free_steps"] / max(1, row["live_steps"])
        }

    return {
        "success_rate": report["summary"]["success_rate"]["value"],
        "robots": rows["failed"]["robots"] + rows["reached"]["robots"],
        "failed": rows["failed"]["robots"],
        "decisions": ex["decisions"],
        "counts": {
            k: ex[k]
            for k in (
                *HOLD_COUNTS,
                "waiting",
                "deadlocked_robots",
                "deadlock_groups",
                "deadlocked_steps",
            )
        },
        "per_decision": {k: ex[k] / decisions for k in (*HOLD_COUNTS, "waiting")},
        "held_free_share_of_changed": ex["held_free"] / max(1, ex["changed"]),
        "failed_share": shares(rows["failed"]),
        "reached_share": shares(rows["reached"]),
        "maps_with_deadlock": sum(bool(m["execution"]["deadlocks"]) for m in per_map),
        "collisions_per_robot": report["summary"]["collisions_per_robot"]["value"],
        "seconds": report.get("seconds"),
    }


def pooled_difference(base: list, cand: list, samples: int = 1000, seed: int = 0) -> dict:
    """Success rate (and all-home rate) candidate − paper over every policy: per world
    the mean over policies of the paired difference, with a 95 % percentile interval of
    the bootstrap over worlds (a drawn world brings all its policies). The policies are
    paired on the same worlds, so they are not resampled."""

    def per_world(side: list, metric: str) -> np.ndarray:  # (policies, worlds)
        if metric == "success_rate":
            return np.array([[r.reached.mean() for r in records] for records in side])
        return np.array([[float(r.reached.all()) for r in records] for records in side])

    rng = np.random.default_rng(seed)
    worlds = len(base[0])
    picks = rng.integers(0, worlds, size=(samples, worlds))
    out = {}
    for metric in ("success_rate", "all_success_rate"):
        diff = (per_world(cand, metric) - per_world(base, metric)).mean(axis=0)  # (worlds,)
        boot = diff[picks].mean(axis=1)
        low, high = np.percentile(boot, [2.5, 97.5])
        out[metric] = {"value": float(diff.mean()), "ci_low": float(low), "ci_high": float(high)}
    return out


def fmt_ci(d: dict[str, float], scale: float = 100.0) -> str:
    return f"{scale * d['value']:+.1f} [{scale * d['ci_low']:+.1f}, {scale * d['ci_high']:+.1f}]"


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--maps", type=int, default=50)
    parser.add_argument(
        "--seed",
        type=int,
        default=0,
        help="evaluation seed (0: holds.json and REPORT.md; other seeds, fresh worlds to "
        "confirm a variant: holds-seed{S}.json and confirm-seed{S}.md)",
    )
    parser.add_argument("--policies", nargs="+", default=list(DEFAULT_POLICIES))
    parser.add_argument("--worlds", nargs="+", default=["complex", "walls"])
    parser.add_argument("--variants", nargs="+", default=["paper"], choices=sorted(VARIANTS))
    parser.add_argument("--runs", type=Path, default=Path("/work/runs/comm"))
    parser.add_argument("--data", type=Path, default=Path("/work/data/walls-grid-10k"))
    args = parser.parse_args(argv)
    if "paper" not in args.variants:
        args.variants.insert(0, "paper")

    cells: dict[str, dict[str, dict[str, Any]]] = {}
    paths: dict[tuple[str, str, str], Path] = {}
    for kind in args.worlds:
        config = world_config(kind, args.data)
        for variant in args.variants:
            for name in args.policies:
                spec = policy_spec(name, args.runs)
                path = run_one(name, spec, kind, config, variant, args.maps, args.seed)
                paths[name, kind, variant] = path
                report = json.loads(path.read_text())
                cell = analyse(report, config.l_step)
                cells.setdefault(kind, {}).setdefault(variant, {})[name] = cell
                print(
                    kind,
                    variant,
                    name,
                    f"SR {cell['success_rate']:.3f}",
                    f"held_free/dec {cell['per_decision']['held_free']:.3f}",
                    f"deadlocked {cell['counts']['deadlocked_robots']}",
                    flush=True,
                )

    differences: dict[str, dict[str, dict[str, Any]]] = {}
    for kind in args.worlds:
        for variant in args.variants:
            if variant == "paper":
                continue
            base = [load_episodes(paths[n, kind, "paper"]) for n in args.policies]
            cand = [load_episodes(paths[n, kind, variant]) for n in args.policies]
            out = {n: closed_loop_difference(b, c) for n, b, c in zip(args.policies, base, cand)}
            out["pooled"] = pooled_difference(base, cand)
            differences.setdefault(kind, {})[variant] = out

    result = {
        "command": "PYTHONPATH=. OMP_NUM_THREADS=1 python benchmarks/execution_holds.py "
        + " ".join(argv if argv is not None else __import__("sys").argv[1:]),
        "machine": f"{platform.node()} {platform.processor() or platform.machine()}, "
        "1 process, 1 torch thread (shared 2-core machine)",
        "maps": args.maps,
        "seed": args.seed,
        "variants": {v: VARIANTS[v] for v in args.variants},
        "cells": cells,
        "differences": differences,
    }
    OUT.mkdir(parents=True, exist_ok=True)
    if args.seed == 0:
        (OUT / "holds.json").write_text(json.dumps(result, indent=1) + "\n")
        write_report(OUT / "REPORT.md", report_markdown(result, args))
    else:
        (OUT / f"holds-seed{args.seed}.json").write_text(json.dumps(result, indent=1) + "\n")
        (OUT / f"confirm-seed{args.seed}.md").write_text(report_markdown(result, args))
    return result


BEGIN, END = "<!-- tables: written by benchmarks/execution_holds.py -->", "<!-- /tables -->"


def write_report(path: Path, tables: str) -> None:
    """Write ``tables`` between the markers of ``path``, keeping the text around them."""
    block = f"{BEGIN}\n{tables}{END}\n"
    text = path.read_text() if path.exists() else ""
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        text = head + block + rest.split(END, 1)[1].lstrip("\n")
    else:
        text = block + text
    path.write_text(text)


def report_markdown(result: dict[str, Any], args) -> str:
    lines = [
        "# Holds and deadlocks of the safe sequential execution (issue 29, item 3)",
        "",
        f"Command: `{result['command']}`  ",
        f"Machine: {result['machine']}.  ",
        f"Worlds: the first {result['maps']} evaluation worlds of seed {result['seed']} per kind "
        "(`complex`: default env; `walls`: the walls-grid data set's env).",
        "",
        'Counters (per robot decision; `mrpp_agents/policies/safety.py`, "Holds"): '
        "*changed* = executed action differs from the policy's top action; *held free* = "
        "changed although the top action was collision-free given the final moves of all "
        "neighbours and the lidar (split by the rule that rejected it); *stopped* = a "
        "move turned into stop; *waiting* = stopped by rule 2 (robot-steps). "
        "*Deadlocked* = robots that waited, held only by each other, for at least the "
        'last 10 steps of the episode ("Deadlock"). Failed shares: of the robots that '
        "missed their goal, the share deadlocked at the end / held free at least once / "
        "waited at least once / wandered (path >= 80 % of the longest possible).",
        "",
    ]
    for kind, variants in result["cells"].items():
        lines += [f"## {kind}", ""]
        lines.append(
            "| variant | policy | SR | changed | held free | by static | by dynamic | by loops "
            "| stopped | stopped free | waiting | deadlocked robots (groups) | failed: "
            "deadlocked | failed: held free | failed: waited | failed: wandered "
            "| held free per live step, failed / reached robots | collisions per robot |"
        )
        lines.append("|" + "---|" * 18)
        for variant, cells in variants.items():
            for name, c in cells.items():
                pd, fs = c["per_decision"], c["failed_share"]
                held = [f"{100 * pd[f'held_free_{r}']:.2f} %" for r in RULES]
                lines.append(
                    f"| {variant} | {name} | {100 * c['success_rate']:.1f} % "
                    f"| {100 * pd['changed']:.1f} % | {100 * pd['held_free']:.2f} % | "
                    + " | ".join(held)
                    + f" | {100 * pd['stopped']:.2f} % | {100 * pd['stopped_free']:.2f} % "
                    f"| {100 * pd['waiting']:.2f} % "
                    f"| {c['counts']['deadlocked_robots']} ({c['counts']['deadlock_groups']}) "
                    f"| {100 * fs['deadlocked']:.1f} % | {100 * fs['held_free']:.1f} % "
                    f"| {100 * fs['waited']:.1f} % | {100 * fs['wandered']:.1f} % "
                    f"| {100 * fs['held_free_per_step']:.1f} % / "
                    f"{100 * c['reached_share']['held_free_per_step']:.1f} % "
                    f"| {c['collisions_per_robot']:.4f} |"
                )
        lines.append("")
    if result["differences"]:
        lines += [
            "## Variants against the paper's rule (candidate − paper, same worlds)",
            "",
            "Percentage points, 95 % paired bootstrap interval over worlds "
            "(`closed_loop_difference` per policy; pooled: the mean over the policies of "
            "the per-world difference, bootstrap over worlds).",
            "",
            "| worlds | variant | policy | success rate | all home | collisions/robot |",
            "|---|---|---|---|---|---|",
        ]
        for kind, variants in result["differences"].items():
            for variant, per in variants.items():
                for name, d in per.items():
                    collisions = d.get("collisions_per_robot")
                    lines.append(
                        f"| {kind} | {variant} | {name} | {fmt_ci(d['success_rate'])} "
                        f"| {fmt_ci(d['all_success_rate'])} "
                        f"| {'' if collisions is None else fmt_ci(collisions, 1.0)} |"
                    )
        lines.append("")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
