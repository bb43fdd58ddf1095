"""``tables.md``: the header (budget, hardware, versions, what the numbers are), one
section per renderer of :data:`SECTIONS`, and the failed cells with their last output.

A renderer is a function ``(Collected, Footnotes) -> list[str]`` of Markdown lines; a
new table is one more renderer in :data:`SECTIONS`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from mrpp_agents.bench.presets import PAPER_MAPS, PAPER_STEPS, Preset
from mrpp_agents.bench.report.collect import DASH, Collected, collect
from mrpp_agents.bench.report.dagger_gain import dagger_gain_md, dagger_gain_report
from mrpp_agents.bench.report.evidence import ceiling_md, comparisons_md, open_loop_md
from mrpp_agents.bench.report.finetune_gain import finetune_md, finetune_report
from mrpp_agents.bench.report.format import Footnotes, md_safe, md_table
from mrpp_agents.bench.report.tables import model_name, table1_md, table2_md, table3_md
from mrpp_agents.bench.results import BenchResults
from mrpp_agents.bench.speed import BENCHMARKS
from mrpp_agents.bench.speed.report import Figure, format_value

# --------------------------------------------------------------------------- header


def budget_line(preset: Preset) -> str:
    """The preset's budget in one sentence, beside the paper's."""
    if not _paper_tables(preset) and preset.finetune is not None:
        f = preset.finetune
        seeds = ", ".join(str(s) for s in f.seeds)
        return (
            f"PPO fine-tuning of `{f.init}` for {f.config.timesteps:,} team steps per run "
            f"(validation every {f.config.eval_every:,} on {f.config.eval_maps} "
            f"world{'s' * (f.config.eval_maps > 1)} of seed {f.config.eval_seed}), training "
            f"seeds {seeds}; test on {f.test_maps} {f.map_type} world"
            f"{'s' * (f.test_maps > 1)} of seed {f.test_seed}"
        )
    e, t = preset.env, preset.train
    n_ds = len(preset.datasets)
    seeds = ", ".join(str(s) for s in preset.seeds)
    steps = preset.optimizer_steps
    training = (
        f"{t.epochs} epoch{'s' * (t.epochs > 1)} × {t.iterations:,} iterations × "
        f"{t.batch_size} snapshots = {steps:,} optimizer step{'s' * (steps > 1)} per run "
        f"(the paper: {PAPER_STEPS:,})"
    )
    if preset.head is not None:
        h = preset.head
        training = (
            f"the frozen-encoder protocol: one {model_name(preset.stage1_model)} per data set "
            f"trained end to end for "
            f"{training}, then every head trained on its cached encoder features for "
            f"{h.steps:,} steps × {h.batch_size} snapshots"
        )
    return (
        f"{n_ds} data set{'s' * (n_ds > 1)} × {preset.snapshots:,} snapshots "
        f"({e.n_robots}-robot teams, {e.n_obstacles} obstacles); training {training}; seeds {seeds} (the paper: best of 5); hops "
        f"{', '.join(str(h) for h in preset.hops)}; closed loop on {preset.eval_maps:,} "
        f"map{'s' * (preset.eval_maps > 1)} per map type (the paper: {PAPER_MAPS})"
    )


def plumbing_note(preset: Preset) -> list[str]:
    return [
        f"> **A plumbing check, not results.** The `{preset.name}` preset trains each "
        f"model for {preset.optimizer_steps:,} optimizer step"
        f"{'s' * (preset.optimizer_steps > 1)} on {preset.snapshots:,} snapshots and "
        f"evaluates on {preset.eval_maps} map{'s' * (preset.eval_maps > 1)}: it shows that "
        "every stage runs end to end. Its numbers are near chance, say nothing about the "
        "models, and must not be compared with the paper's (printed beside them only to "
        "check the layout). Use `--preset quick` (about an hour on 2 cores) for results.",
        "",
    ]


def speed_targets_line(col: Collected) -> str | None:
    """``all N met`` / ``K of N not met: …`` over the ok speed cells; ``None`` if none."""
    figures = [(r.name, f) for r in col.speed if r.ok for f in r.figures if f.target]
    if not figures:
        return None
    missed = [(n, f) for n, f in figures if f.met is False]
    if not missed:
        return f"all {len(figures)} met"
    listed = "; ".join(_figure_text(f) for _, f in missed)
    return f"{len(missed)} of {len(figures)} not met — {listed}"


def _figure_text(f: Figure) -> str:
    return f"{f.subject}: {format_value(f.value)} {f.quantity} (target {_target_text(f)})"


def _target_text(f: Figure) -> str:
    op = {">=": "≥", "<=": "≤"}.get(f.target.op, f.target.op)
    return f"{op} {format_value(f.target.bound)}"


def header(col: Collected) -> list[str]:
    results = col.results
    env = results.env
    preset = results.preset
    lines = [f"# MRPP-GeoGNN benchmark — preset `{results.preset_name or '?'}`", ""]
    if preset is not None and preset.plumbing_check:
        lines += plumbing_note(preset)
    seeds = "?"
    if preset is not None:
        shown = preset.seeds if _paper_tables(preset) or preset.finetune is None else (
            preset.finetune.seeds)  # fmt: skip
        seeds = ", ".join(str(s) for s in shown)
    hw = [f"device `{env.get('device', '?')}`"]
    for k, label in (("cpu", "CPU"), ("cpus", "CPU count"), ("platform", "platform")):
        if env.get(k):
            hw.append(f"{label} `{env[k]}`")
    version_keys = ["python", "torch", "numpy", "mrpp_geognn"]
    versions = [f"{k} {env[k]}" for k in version_keys if env.get(k)]
    shown = {*version_keys, "cpu", "cpus", "platform", "device"}
    rest = [f"{k}={v}" for k, v in env.items() if k not in shown]
    lines.append(f"- Budget: {budget_line(preset) if preset else '? (no preset_config)'}")
    lines += [
        f"- Seeds: {seeds}",
        f"- Hardware: {'; '.join(hw)}",
        f"- Versions: {', '.join(versions) if versions else '?'}",
    ]
    if rest:
        lines.append(f"- Environment: {', '.join(rest)}")
    records = results.records
    n_ok = sum(r.ok for r in records)
    n_failed = sum(r.failed for r in records)
    pending = len(records) - n_ok - n_failed
    cells = f"- Cells: {len(records)} ({n_ok} ok, {n_failed} failed"
    cells += f", {pending} not run)" if pending else ")"
    lines.append(cells)
    speed = speed_targets_line(col)
    if speed is not None:
        lines.append(f"- Speed targets: {speed}")
    lines.append("")
    if preset is None or _paper_tables(preset):
        lines += [
            f"Every cell reads `ours (paper)`. `{DASH}`: not run by this preset (or not in "
            "the paper); `failed [Fn]`: every seed failed, see *Failed cells* at the end. The "
            "paper's numbers are from its ROS setting (15 robots, 500 maps); ours from this "
            "package's simulator and this preset's budget (above).",
            "",
        ]
    return lines


def _paper_tables(preset: Preset) -> bool:
    return bool(set(preset.tables) & {"table1", "table2", "table3"})


# --------------------------------------------------------------------------- speed


def speed_md(col: Collected, notes: Footnotes) -> list[str]:
    """One table of headline figures per speed cell, targets and their verdicts."""
    lines = [
        "## Speed",
        "",
        "Headline figures of each speed benchmark (every number, with its seeds, counts and "
        "configs, is in the cell's `details` in `results.json`). A target that is not met "
        "is a measurement on this machine (other processes slow it down), not a failure.",
        "",
    ]
    if not col.speed:
        return [*lines, f"{DASH} (no speed cells in this run)", ""]
    for r in col.speed:
        title = BENCHMARKS[r.name].title if r.name in BENCHMARKS else r.name
        if not r.ok:
            status = f"failed {notes.mark(r)}" if r.failed else "not run"
            lines += [f"### `{r.name}` — {title}: {status}", ""]
            continue
        lines += [f"### `{r.name}` — {title}", ""]
        grid = _grid(r.figures)
        if grid is not None:
            lines += md_table(*grid)
        elif r.figures:
            rows = [_speed_row(f) for f in r.figures]
            lines += md_table(["measured", "figure", "value", "target"], rows)
        else:
            lines.append(DASH)
        lines += [""] + [f"Note: {n}" for n in r.notes] + ([""] if r.notes else [])
    return lines


def _grid(figures: tuple[Figure, ...]) -> tuple[list[str], list[list[str]]] | None:
    """Header and rows of ``figures`` as subjects × quantities when they form a full grid
    without targets (e.g. the policy benchmark's networks), else ``None``."""
    subjects = list(dict.fromkeys(f.subject for f in figures))
    quantities = list(dict.fromkeys(f.quantity for f in figures))
    cells = {(f.subject, f.quantity): f for f in figures}
    if len(subjects) < 2 or len(cells) != len(figures) or any(f.target for f in figures):
        return None
    if len(cells) != len(subjects) * len(quantities):
        return None
    rows = [[md_safe(s)] + [format_value(cells[s, q].value) for q in quantities] for s in subjects]
    return ["measured", *quantities], rows


def _speed_row(f: Figure) -> list[str]:
    target = ""
    if f.target is not None:
        target = f"{_target_text(f)}: {'met' if f.met else '**not met**'}"
    return [md_safe(f.subject), f.quantity, format_value(f.value), target]


# --------------------------------------------------------------------------- failures


def failures_md(col: Collected, notes: Footnotes) -> list[str]:
    """Every failed record (footnoted or not) with its error and last output lines."""
    for r in col.records:
        if r.failed:
            notes.mark(r)
    lines = ["## Failed cells", ""]
    if not notes.items:
        lines.append("None.")
    for key, (n, r) in notes.items.items():
        lines.append(f"- [{n}] `{key}`: {md_safe(r.error or 'no error message')}")
        if r.log_tail:
            body = [ln.replace("```", "'''") for ln in r.log_tail]
            lines += ["", "  ```text", *(f"  {ln}" for ln in body), "  ```", ""]
    unreadable = col.results.unreadable
    if unreadable:
        lines += ["", "Unreadable records (skipped):", ""]
        lines += [f"- {md_safe(u)}" for u in unreadable]
    if col.other:
        keys = ", ".join(f"`{r.key}`" for r in col.other)
        lines += ["", f"Cells not shown in any table: {keys}"]
    return lines


# --------------------------------------------------------------------------- entry


Renderer = Callable[[Collected, Footnotes], list[str]]

SECTIONS: tuple[Renderer, ...] = (
    table1_md,
    open_loop_md,
    ceiling_md,
    table2_md,
    table3_md,
    comparisons_md,
    speed_md,
)
"""The renderers of ``tables.md``'s sections, in order (the failures section is last);
a preset that runs none of the paper's tables (the fine-tuning experiment) leaves out
all but :func:`speed_md`, and that one too unless it runs the speed table."""


def experiments_md(col: Collected, notes: Footnotes) -> list[str]:
    """The sections of the preset's experiments (:mod:`mrpp_agents.bench.experiments`)."""
    preset, lines = col.results.preset, []
    if preset is not None and preset.finetune is not None:
        lines += finetune_md(finetune_report(col.results))
    if preset is not None and preset.dagger_gain is not None:
        lines += dagger_gain_md(dagger_gain_report(col.results))
    return lines


def sections(preset: Preset | None) -> tuple[Renderer, ...]:
    """The renderers of ``preset``'s ``tables.md`` (:data:`SECTIONS` and
    :func:`experiments_md`)."""
    if preset is None:
        return SECTIONS
    if _paper_tables(preset):
        return (*SECTIONS, experiments_md)
    return ((speed_md,) if "speed" in preset.tables else ()) + (experiments_md,)


def render_markdown(results: BenchResults | dict[str, Any]) -> str:
    """The content of ``tables.md`` for ``results`` (a :class:`BenchResults` or a
    ``results.json`` object of either format)."""
    if not isinstance(results, BenchResults):
        results = BenchResults.from_json(results)
    col = collect(results)
    notes = Footnotes()
    lines = header(col)
    for section in sections(results.preset):
        lines += section(col, notes)
    lines += failures_md(col, notes)
    return "\n".join(lines) + "\n"


__all__ = [
    "SECTIONS",
    "budget_line",
    "experiments_md",
    "header",
    "render_markdown",
    "sections",
    "speed_md",
]
