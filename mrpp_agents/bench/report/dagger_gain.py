"""The DAgger-gain report (presets with ``dagger_gain``, :class:`~mrpp_agents.bench.
experiments.DaggerGain`): ``dagger_gain.json`` and ``dagger_gain.md``, from a bench
folder's records.

Per evaluation column × closed-loop model × safety layer on / off, a *cell*: the
expert's, BC's and each shown DAgger variant's (``best.pt``; the last round when
``DaggerGain.last`` says so) SR, all-robots-home rate, flowtime increase of the robots
that arrived (FT) and makespan with 95 % bootstrap intervals over maps (the closed-loop
cells' summaries; the expert's on the same first maps, :class:`~mrpp_agents.bench.
records.GapRecord`), DAgger − BC paired over maps (the comparison cells: one network per
arm, so their two-level bootstrap is the paired one), and the fraction of BC's SR gap to
the expert that DAgger closes, ``(SR_dagger − SR_bc) / (SR_expert − SR_bc)``
(:class:`~mrpp_agents.bench.records.GapRecord`). Target (the issue): at least half the
gap with safety, more than that and more than with safety without it; reported as met /
not met. Then the DAgger runs' ``rounds.csv`` rows and diagnostics
(:class:`~mrpp_agents.bench.records.DiagnosticsRecord`), and the cells' run times.

:func:`dagger_gain_markdown` renders a ``dagger_gain.json`` (also one written before the
experiment ran in the harness, e.g. ``results/dagger/dagger_gain.json``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mrpp_agents.bench.protocol import EVAL_WORLDS
from mrpp_agents.bench.records import (
    CompareRecord,
    DaggerRecord,
    DataRecord,
    DiagnosticsRecord,
    GapRecord,
    RolloutRecord,
    TrainRecord,
    keys,
)
from mrpp_agents.bench.results import BenchResults

REPORTED = ("success_rate", "all_success_rate", "flowtime_increase_success", "makespan")
LABELS = {
    "success_rate": "SR",
    "all_success_rate": "all home",
    "flowtime_increase_success": "FT (%)",
    "makespan": "makespan",
}
REPORT_FILE = "dagger_gain.json"
TABLE_FILE = "dagger_gain.md"
EXPERT_NOTE = "the expert is never wrapped in the safety layer (mrpp evaluate)"


def _metrics(summary: Any) -> dict[str, dict[str, float]]:
    full = summary.to_json()
    return {m: full[m] for m in REPORTED}


def _variants(preset, dagger: DaggerRecord) -> list[tuple[bool, str]]:
    """``(last, label)`` of the DAgger variants a cell shows."""
    out = [(False, f"DAgger best.pt (round {dagger.best_round})")]
    last = preset.dagger_gain.last
    if last == "always" or (last == "auto" and dagger.best_round == 0):
        out.append((True, f"DAgger last round ({preset.dagger.rounds})"))
    return out


def _cell(by_key, preset, m: str, model: str, hops: int, safety: bool) -> dict | None:
    """The report cell of (column, model, safety), ``None`` until its records finished."""
    dagger = by_key.get(keys.dagger(m, model, hops))
    bc = by_key.get(keys.rollout("table2", m, model, hops, safety=safety))
    if not isinstance(dagger, DaggerRecord) or not isinstance(bc, RolloutRecord):
        return None
    bc_name = keys.subject(model, hops, safety=safety)
    variants, maps, expert = [], None, None
    for last, label in _variants(preset, dagger):
        kind = "dagger-last" if last else "dagger"
        roll = by_key.get(keys.rollout("table2", m, model, hops, dagger=True, last=last,
                                       safety=safety))  # fmt: skip
        cand = keys.subject(model, hops, dagger=True, last=last, safety=safety)
        pair = by_key.get(keys.compare("table2", m, cand, bc_name))
        gap = by_key.get(keys.gap(m, model, hops, last, safety))
        if not (isinstance(roll, RolloutRecord) and isinstance(pair, CompareRecord)
                and isinstance(gap, GapRecord)):  # fmt: skip
            return None
        maps, expert = gap.maps, gap.expert
        variants.append({
            "kind": kind,
            "label": label,
            "summary": _metrics(roll.summary),
            "paired_difference": _metrics(pair.diff),
            "gap_closed": {"value": gap.gap_closed, "ci_low": gap.gap_ci_low,
                           "ci_high": gap.gap_ci_high},
        })  # fmt: skip
    return {"model": model, "safety": safety, "maps": maps, "expert": _metrics(expert),
            "bc": _metrics(bc.summary), "variants": variants}  # fmt: skip


def _targets(cells: list[dict[str, Any]]) -> None:
    """Each variant's target and whether it is met (module docstring), in place."""
    for cell in cells:
        for variant in cell["variants"]:
            closed = variant["gap_closed"]["value"]
            if cell["safety"]:
                variant["target"] = "at least 0.5"
                variant["target_met"] = bool(closed >= 0.5)
                continue
            on = next((c for c in cells if c["model"] == cell["model"] and c["safety"]), None)
            same = next((v for v in (on or {}).get("variants", ())
                         if v["kind"] == variant["kind"]), None)  # fmt: skip
            above = same is not None and closed > same["gap_closed"]["value"]
            variant["target"] = "at least 0.5 and above the safety-on value"
            variant["target_met"] = bool(closed >= 0.5 and above)


def dagger_gain_report(results: BenchResults, command: str | None = None) -> dict | None:
    """``dagger_gain.json`` of a bench folder's records (module docstring): the cells
    whose records all finished; ``None`` for a preset without ``dagger_gain``."""
    preset = results.preset
    if preset is None or preset.dagger_gain is None:
        return None
    by_key = {r.key: r for r in results.records if r.ok}
    cells, rounds, on_policy, fit, seconds = [], {}, {}, {}, {}
    for r in results.records:
        if isinstance(r, DataRecord):
            seconds["data"] = r.seconds
    for m in preset.eval_map_types:
        for model in preset.closed_loop_models:
            hops = preset.table2_hops if model != "cnn" else preset.hops[0]
            for s in preset.seeds:
                train = by_key.get(keys.train("table1", EVAL_WORLDS[m], model, hops, s))
                if isinstance(train, TrainRecord):
                    seconds[f"bc-{model}"] = train.seconds
            dagger = by_key.get(keys.dagger(m, model, hops))
            if dagger is not None:
                seconds[f"dagger-{model}"] = dagger.seconds
            for safety in (True, False):
                cell = _cell(by_key, preset, m, model, hops, safety)
                if cell is not None:
                    cells.append(cell)
            diagnostics = by_key.get(keys.diagnostics(m, model, hops))
            if isinstance(diagnostics, DiagnosticsRecord):
                values = diagnostics.values
                rounds[model], on_policy[model] = values["rounds"], values["on_policy"]
                fit[model] = values["fit"]
    _targets(cells)
    seconds["test"] = sum(r.seconds or 0.0 for r in results.records
                          if isinstance(r, RolloutRecord) and r.ok)  # fmt: skip
    return _report(results, command, cells, rounds, on_policy, fit, seconds)


def _report(results, command, cells, rounds, on_policy, fit, seconds) -> dict[str, Any]:
    preset, env = results.preset, results.env
    d = preset.dagger
    settings = {
        "models": ",".join(preset.closed_loop_models),
        "snapshots": preset.snapshots,
        "bc_epochs": preset.train.epochs,
        "bc_iterations": preset.train.iterations,
        "rounds": d.rounds,
        "episodes_per_round": d.episodes_per_round,
        "steps_per_round": d.steps_per_round,
        "val_maps": d.val_maps,
        "beta": d.beta,
        "collect_safety": "on" if d.safety else "off",
        "test_maps": preset.eval_maps,
        "test_maps_safety_off": preset.safety_off_maps,
        "test_seed": preset.eval_seed,
        "last": preset.dagger_gain.last,
    }
    return {
        "command": command or f"mrpp bench --preset {preset.name}",
        "dataset": ",".join(EVAL_WORLDS[m] for m in preset.eval_map_types),
        "map_type": ",".join(preset.eval_map_types),
        "test_maps": preset.eval_maps,
        "test_seed": preset.eval_seed,
        "settings": settings,
        "test_maps_safety_off": preset.safety_off_maps,
        "expert_safety_note": EXPERT_NOTE,
        "cells": cells,
        "rounds": rounds,
        "on_policy": on_policy,
        "fit": fit,
        "seconds": {k: round(v or 0.0, 1) for k, v in seconds.items()},
        "total_seconds": round(sum(r.seconds or 0.0 for r in results.records), 1),
        "total_seconds_note": "the sum of the cells' run times, not a measured wall time "
        "(cells of a stage overlap with workers > 1)",
        "hardware": f"{env.get('cpu', '?')}, {env.get('cpus', '?')} CPUs",
        "versions": {"torch": env.get("torch"), "python": env.get("python")},
    }


def dagger_gain_markdown(report: dict[str, Any]) -> str:
    """The tables of a ``dagger_gain.json`` report: every cell's metrics and DAgger − BC,
    then the SR gap closed against its target."""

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


def write_dagger_gain_report(
    results: BenchResults, out_dir: Path, command: str | None = None
) -> list[Path]:
    """``dagger_gain.json`` and ``dagger_gain.md`` into ``out_dir``."""
    report = dagger_gain_report(results, command)
    if report is None:
        return []
    path, table = Path(out_dir) / REPORT_FILE, Path(out_dir) / TABLE_FILE
    path.write_text(json.dumps(report, indent=1) + "\n")
    table.write_text(dagger_gain_markdown(report))
    return [path, table]


def dagger_gain_md(report: dict[str, Any] | None) -> list[str]:
    """The ``tables.md`` section of the comparison."""
    lines = ["## DAgger gain", ""]
    if report is None or not report["cells"]:
        return [*lines, "— (no finished DAgger-gain cell yet)", ""]
    return [*lines, *dagger_gain_markdown(report).splitlines(), ""]


__all__ = [
    "LABELS",
    "REPORTED",
    "dagger_gain_markdown",
    "dagger_gain_md",
    "dagger_gain_report",
    "write_dagger_gain_report",
]
