"""The fine-tuning experiment's report (:class:`~mrpp_agents.bench.experiments.
FinetuneGain`): ``finetune_gain.json`` and its table, from a bench folder's records.

``finetune_gain.json``::

    {"init", "settings": {init, timesteps, map_type, test_maps, test_seed, seeds, lr,
     ent_coef, advantages, shield_rollouts, eval_every, eval_maps, set: {the other
     FinetuneConfig fields that differ from their defaults}},
     "hardware", "versions", "bc": <BC's closed-loop summary>,
     "seeds": [{"seed", "run_dir", "seconds_this_call", "best": <best validation row>,
                "finetuned": <summary>, "paired_difference": {metric: [value, lo, hi]}}],
     "recipe_gain": {metric: [value, lo, hi]}, "recipe_gain_interval": <what it is>}

``paired_difference``: fine-tuned − BC on the same test maps (one network each: the
paired bootstrap over maps, generator seed ``test_seed``); ``recipe_gain``: the mean
over the runs of that difference, with the two-level bootstrap of
:mod:`mrpp_agents.bench.bootstrap` (test maps shared by BC and every run, and the runs'
training seeds; generator seed 0). Both are the comparison cells' numbers
(:class:`~mrpp_agents.bench.records.CompareRecord`).

:func:`rerender_legacy` recomputes a report of the layout the experiment wrote before it
ran in the harness (``finetune_gain.json`` beside ``eval_bc.json`` and
``eval_s<seed>.json``, e.g. ``results/finetune_gain/*/``) with the same statistics.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any

from mrpp_agents.bench.paired import EPISODES_FILE, closed_loop_difference, load_episodes
from mrpp_agents.bench.records import CompareRecord, FinetuneRecord, RolloutRecord, keys
from mrpp_agents.bench.records.summary import Summary
from mrpp_agents.bench.results import BenchResults
from mrpp_agents.rl.config import FinetuneConfig
from mrpp_env.metrics import EpisodeRecord

REPORTED = ("success_rate", "all_success_rate", "flowtime_increase_success", "collisions_per_robot")
"""The metrics of the report's table (collisions stay 0 inside the safe execution)."""
RECIPE_INTERVAL = (
    "95 % two-level bootstrap: test maps (shared by BC and every run) and the runs' "
    "training seeds, each with replacement; BC is one network"
)
FLAGS: dict[str, str] = {
    "timesteps": "timesteps",
    "map_type": "map_type",
    "lr": "learning_rate",
    "ent_coef": "ent_coef",
    "advantages": "advantages",
    "shield_rollouts": "shield_rollouts",
    "eval_every": "eval_every",
    "eval_maps": "eval_maps",
}
"""``settings`` name (``benchmarks/finetune_gain.py``'s flag) → ``FinetuneConfig`` field."""
REPORT_FILE = "finetune_gain.json"
TABLE_FILE = "finetune_gain.md"


def triple(diff: Summary | dict[str, Any], metric: str) -> list[float]:
    """``[value, ci_low, ci_high]`` of ``metric`` in a difference."""
    d = diff.to_json()[metric] if isinstance(diff, Summary) else diff[metric]
    return [d["value"], d["ci_low"], d["ci_high"]]


def config_settings(config: FinetuneConfig) -> dict[str, Any]:
    """The report's view of a run's config: the flagged fields by their flag names
    (:data:`FLAGS`), and ``set``: every other field that differs from the config those
    flags alone give (the training seed excepted)."""
    flagged = {name: getattr(config, field) for name, field in FLAGS.items()}
    base = FinetuneConfig(**{FLAGS[n]: v for n, v in flagged.items()}, seed=config.seed)
    given, default = config.to_json(), base.to_json()
    extra = {
        f.name: given[f.name] for f in fields(FinetuneConfig) if given[f.name] != default[f.name]
    }
    return {**flagged, "set": extra}


def finetune_report(results: BenchResults) -> dict[str, Any] | None:
    """``finetune_gain.json`` of a bench folder's records (module docstring): every seed
    whose run, test cell and comparison finished; ``None`` before BC's test cell did."""
    preset = results.preset
    if preset is None or preset.finetune is None:
        return None
    gain = preset.finetune
    m = gain.map_type
    by_key = {r.key: r for r in results.records if r.ok}
    bc = by_key.get(keys.rollout("finetune", m, keys.BC))
    if not isinstance(bc, RolloutRecord):
        return None
    config = config_settings(gain.config)
    settings = {"init": gain.init, "timesteps": config["timesteps"], "map_type": m,
                "test_maps": gain.test_maps, "test_seed": gain.test_seed,
                "seeds": list(gain.seeds)}  # fmt: skip
    settings.update({k: v for k, v in config.items() if k not in settings})
    seeds = []
    for s in gain.seeds:
        run = by_key.get(keys.finetune(s))
        test = by_key.get(keys.rollout("finetune", m, keys.FINETUNED, seed=s))
        pair = by_key.get(keys.compare("finetune", m, f"s{s}", keys.BC))
        if not (isinstance(run, FinetuneRecord) and test and isinstance(pair, CompareRecord)):
            continue
        seeds.append({
            "seed": s,
            "run_dir": run.run_dir,
            "seconds_this_call": round(run.seconds or 0.0, 1),
            "best": run.best_row,
            "finetuned": test.summary.to_json(),
            "paired_difference": {metric: triple(pair.diff, metric) for metric in REPORTED},
        })  # fmt: skip
    env = results.env
    report = {
        "init": gain.init,
        "settings": settings,
        "hardware": f"{env.get('cpu', '?')}, {gain.config.threads} torch threads",
        "versions": {"torch": env.get("torch"), "python": env.get("python")},
        "bc": bc.summary.to_json(),
        "seeds": seeds,
    }
    recipe = by_key.get(keys.compare("finetune", m, keys.FINETUNED, keys.BC))
    if isinstance(recipe, CompareRecord):
        report["recipe_gain"] = {metric: triple(recipe.diff, metric) for metric in REPORTED}
        report["recipe_gain_interval"] = RECIPE_INTERVAL
    return report


def finetune_table(report: dict[str, Any]) -> str:
    """The per-seed and mean-of-seeds table of a ``finetune_gain.json`` report (points ×
    100 for flowtime), with a line naming the init, budget and test worlds."""
    settings = report["settings"]

    def interval(triple: Sequence[float], metric: str) -> str:
        k = 100.0 if metric.startswith("flowtime") else 1.0
        return f"{k * triple[0]:+.3f} [{k * triple[1]:+.3f}, {k * triple[2]:+.3f}]"

    lines = [
        "",
        f"{report['init']} → PPO {settings['timesteps']} team steps (shield_rollouts="
        f"{settings['shield_rollouts']}), {settings['test_maps']} {settings['map_type']} test "
        f"worlds (seed {settings['test_seed']}); BC: "
        + ", ".join(f"{m} {report['bc'][m]['value']:.3f}" for m in REPORTED),
        "",
        "| seed | best at step | " + " | ".join(f"Δ {m}" for m in REPORTED) + " |",
        "|---" * (len(REPORTED) + 2) + "|",
    ]
    for s in report["seeds"]:
        best = (s["best"] or {}).get("timesteps", "—")
        cells = " | ".join(interval(s["paired_difference"][m], m) for m in REPORTED)
        lines.append(f"| {s['seed']} | {best} | {cells} |")
    if "recipe_gain" in report:
        cells = " | ".join(interval(report["recipe_gain"][m], m) for m in REPORTED)
        lines.append(f"| mean of {len(report['seeds'])} seeds | | {cells} |")
    return "\n".join(lines)


def write_finetune_report(results: BenchResults, out_dir: Path) -> list[Path]:
    """``finetune_gain.json`` and ``finetune_gain.md`` into ``out_dir`` (none before
    BC's test cell finished)."""
    report = finetune_report(results)
    if report is None:
        return []
    path, table = Path(out_dir) / REPORT_FILE, Path(out_dir) / TABLE_FILE
    path.write_text(json.dumps(report, indent=1) + "\n")
    table.write_text(finetune_table(report).lstrip("\n") + "\n")
    return [path, table]


def finetune_md(report: dict[str, Any] | None) -> list[str]:
    """The ``tables.md`` section of the experiment."""
    lines = ["## RL fine-tuning gain", ""]
    if report is None:
        return [*lines, "— (BC's test cell has not finished)", ""]
    return [*lines, *finetune_table(report).lstrip("\n").splitlines(), ""]


# --------------------------------------------------------------------------- test sets


def recipe_gain(
    bc: Sequence[EpisodeRecord], runs: Sequence[Sequence[EpisodeRecord]], samples: int = 1000
) -> dict[str, tuple[float, float, float]]:
    """``{metric: (value, ci_low, ci_high)}``: the mean over the runs (one per training
    seed) of ``metric(run) − metric(bc)``, with the two-level bootstrap (test maps
    shared by BC and every run, and the runs' seeds; generator seed 0): the recipe
    comparison cell's statistic."""
    diff = closed_loop_difference([bc], runs, samples=samples, seed=0)
    return {m: (d["value"], d["ci_low"], d["ci_high"]) for m, d in diff.items()}


def load_test_set(
    folder: Path, seeds: Sequence[int], bc: Path | None = None
) -> tuple[list[EpisodeRecord], list[list[EpisodeRecord]]]:
    """(BC's records, one record list per seed) of one experiment folder: a bench folder
    of the ``finetune`` table (``runs/finetune/<map type>/...``) or the layout before it
    (``eval_bc.json`` or ``bc``, and ``eval_s<seed>.json``)."""
    folder = Path(folder)
    tests = sorted((folder / "runs" / "finetune").glob(f"*/{keys.BC}/{EPISODES_FILE}"))
    if tests:
        column = tests[0].parent.parent
        bc_records = load_episodes(bc or column / keys.BC / EPISODES_FILE)
        runs = [load_episodes(column / keys.FINETUNED / f"s{s}" / EPISODES_FILE) for s in seeds]
        return bc_records, runs
    bc_records = load_episodes(bc if bc is not None else folder / "eval_bc.json")
    return bc_records, [load_episodes(folder / f"eval_s{s}.json") for s in seeds]


def rerender_legacy(out: Path, bc_eval: Path | None = None) -> dict[str, Any]:
    """``out/finetune_gain.json`` (the layout before the harness) with its recipe gain
    recomputed from the cached evaluations (``eval_bc.json`` or ``bc_eval``, and
    ``eval_s<seed>.json``), rewritten; returns it.

    Raises:
        ValueError: BC's evaluation is not the report's (its summary differs, or the
            per-seed paired differences it gives are not the stored ones).
    """
    path = Path(out) / REPORT_FILE
    report = json.loads(path.read_text())
    bc_path = bc_eval if bc_eval is not None else Path(out) / "eval_bc.json"
    if json.loads(bc_path.read_text())["summary"] != report["bc"]:
        raise ValueError(f"{bc_path}: BC summary differs from {path}'s 'bc'")
    seeds = [s["seed"] for s in report["seeds"]]
    bc, runs = load_test_set(Path(out), seeds, bc_path)
    test_seed = report["settings"]["test_seed"]
    for s, records in zip(report["seeds"], runs, strict=True):
        diff = closed_loop_difference([bc], [records], seed=test_seed)
        for m in REPORTED:
            if triple(diff, m) != s["paired_difference"][m]:
                raise ValueError(
                    f"{bc_path} with eval_s{s['seed']}.json does not reproduce {path}'s "
                    f"paired {m} {s['paired_difference'][m]} (got {triple(diff, m)})"
                )
    recipe = recipe_gain(bc, runs)
    report["recipe_gain"] = {m: list(recipe[m]) for m in REPORTED}
    report["recipe_gain_interval"] = RECIPE_INTERVAL
    path.write_text(json.dumps(report, indent=1) + "\n")
    return report


__all__ = [
    "FLAGS",
    "RECIPE_INTERVAL",
    "REPORTED",
    "config_settings",
    "finetune_md",
    "finetune_report",
    "finetune_table",
    "recipe_gain",
    "rerender_legacy",
    "load_test_set",
    "write_finetune_report",
]
