"""Does DAgger (closed-loop imitation with the online expert) beat behaviour cloning?

Command (the README's table; ``results/dagger/``)::

    python benchmarks/dagger_gain.py --out bench/dagger --report results/dagger \\
        --snapshots 2000 --bc-epochs 4 --bc-iterations 60 \\
        --rounds 3 --episodes-per-round 8 --steps-per-round 80 --val-maps 10 \\
        --test-maps 200 --test-maps-safety-off 200 --workers 2

A thin wrapper of the bench harness: it builds the ``dagger-gain`` preset from the
flags (a :class:`~mrpp_agents.bench.presets.Preset` with a ``dagger`` config and
:class:`~mrpp_agents.bench.experiments.DaggerGain`) and runs it into ``--out``
(``mrpp bench --preset dagger-gain --out DIR`` runs the command above with
``--last always``). Every stage is a typed, resumable harness cell, so rerunning the
command resumes it and re-reports from the cached evaluations; a folder belongs to one
set of flags (its cells are bound to the preset they ran with, so a changed flag reruns
them: finished runs resume at once).

1. Data: ``complex-random`` (seed 0, ``--snapshots`` snapshots, 3:1:1 train:test:val by
   world) into ``OUT/data`` (:class:`~mrpp_agents.bench.records.DataRecord`).
2. BC baselines: each ``--models`` network (hops 2) for ``--bc-epochs`` x
   ``--bc-iterations`` Adam steps (batch 16, lr 1e-3, seed 0); ``best.pt`` = best
   validation accuracy (:class:`~mrpp_agents.bench.records.TrainRecord`, Table I).
3. DAgger: :func:`mrpp_agents.dagger.dagger` from each BC run on the same data
   (``--rounds`` rounds of ``--episodes-per-round`` episodes, ``--steps-per-round``
   steps each, ``--beta``, collection inside the safety layer unless ``--collect-safety
   off``); ``best.pt`` = best closed-loop validation SR over rounds 0..K (seed 1 worlds)
   (:class:`~mrpp_agents.bench.records.DaggerRecord`), and its diagnostics
   (:class:`~mrpp_agents.bench.records.DiagnosticsRecord`).
4. Test: the expert once, and every BC and DAgger policy (``best.pt`` and the last
   round) with the safe sequential execution on and off, on the *same* ``--test-maps``
   complex worlds (``--test-maps-safety-off`` without it: the first ones of the same
   stream; evaluation seed ``--test-seed``, never used for any selection)
   (:class:`~mrpp_agents.bench.records.RolloutRecord`, Table II).
5. Report (:mod:`mrpp_agents.bench.report.dagger_gain`): SR, all-robots-home rate,
   flowtime increase of the robots that arrived (FT) and makespan of each policy with
   95 % bootstrap intervals over maps, DAgger − BC as a paired difference (the harness's
   comparison cells, :func:`mrpp_agents.bench.paired.closed_loop_difference`; one network
   per arm, so its two-level bootstrap is the paired one over maps), and the fraction of
   BC's SR gap to the expert that DAgger closes, ``(SR_dagger - SR_bc) / (SR_expert -
   SR_bc)``, with a paired bootstrap interval (:class:`~mrpp_agents.bench.records.
   GapRecord`). Target (the issue): at least half the gap with safety, more without it;
   reported as met / not met. ``--last`` says when the last round is shown (``auto``:
   when ``best.pt`` is the init's; it is evaluated unless ``never``). Writes
   ``dagger_gain.json`` and ``dagger_gain.md`` into ``--out`` and ``--report``, and
   copies each DAgger run's ``rounds.csv`` into ``--report``.

``--rerender`` only re-renders ``--report``'s ``dagger_gain.md`` from its
``dagger_gain.json`` (e.g. the checked-in ``results/dagger/``).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from mrpp_agents.bc.config import TrainConfig
from mrpp_agents.bench.experiments import LAST_CHOICES, DaggerGain
from mrpp_agents.bench.harness import run_bench
from mrpp_agents.bench.presets import Preset
from mrpp_agents.bench.records import DaggerRecord
from mrpp_agents.bench.records.diagnostics import ROUNDS
from mrpp_agents.bench.report.dagger_gain import (
    REPORT_FILE,
    TABLE_FILE,
    dagger_gain_markdown,
    write_dagger_gain_report,
)
from mrpp_agents.bench.results import BenchResults
from mrpp_agents.dagger import DaggerConfig

DATASET = "complex-random"
MAP_TYPE = "complex"


def preset_of(args: argparse.Namespace) -> Preset:
    """The ``dagger-gain`` preset of the command line."""
    dagger = DaggerConfig(
        rounds=args.rounds,
        episodes_per_round=args.episodes_per_round,
        steps_per_round=args.steps_per_round,
        val_maps=args.val_maps,
        beta=args.beta,
        safety=args.collect_safety == "on",
    )
    return Preset(
        name="dagger-gain",
        datasets=(DATASET,),
        snapshots=args.snapshots,
        models=tuple(m for m in args.models.split(",") if m),
        hops=(2,),
        seeds=(0,),
        eval_maps=args.test_maps,
        eval_map_types=(MAP_TYPE,),
        table2_hops=2,
        train=TrainConfig(epochs=args.bc_epochs, iterations=args.bc_iterations, seed=0),
        rules=(),
        ceiling_labels=0,
        edge_drop=False,
        dagger=dagger,
        tables=("table1", "table2"),
        eval_seed=args.test_seed,
        dagger_gain=DaggerGain(safety_off_maps=args.test_maps_safety_off, last=args.last),
    )


def copy_rounds(results: BenchResults, out: Path, report: Path, collect_safety: bool) -> None:
    """Each DAgger run's ``rounds.csv`` into ``report`` as ``rounds-dagger-{model}.csv``
    (``-collect-off`` appended when the rounds collected without the safety layer)."""
    for r in results.records:
        if isinstance(r, DaggerRecord) and r.ok:
            name = f"rounds-dagger-{r.model}{'' if collect_safety else '-collect-off'}.csv"
            shutil.copyfile(out / r.run_dir / ROUNDS, report / name)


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
        choices=LAST_CHOICES,
        default="auto",
        help="also show the last round's network: auto = when best.pt is the init's",
    )
    parser.add_argument("--workers", type=int, default=2, help="cells run at once (processes)")
    parser.add_argument(
        "--rerender",
        action="store_true",
        help="only re-render --report's dagger_gain.md from its dagger_gain.json",
    )
    args = parser.parse_args()
    if args.rerender:
        report = json.loads((args.report / REPORT_FILE).read_text())
        table = dagger_gain_markdown(report)
        (args.report / TABLE_FILE).write_text(table)
        print(table)
        return
    results = run_bench(preset_of(args), out=args.out, workers=args.workers)
    bench = BenchResults.from_json(results)
    args.report.mkdir(parents=True, exist_ok=True)
    command = "python benchmarks/dagger_gain.py " + " ".join(sys.argv[1:])
    written = write_dagger_gain_report(bench, args.report, command=command)
    copy_rounds(bench, args.out, args.report, args.collect_safety == "on")
    print(dagger_gain_markdown(json.loads(written[0].read_text())))
    print(f"wrote {', '.join(str(p) for p in written)}")
    failed = [c["key"] for c in results["cells"] if c.get("status") == "failed"]
    if failed:
        raise SystemExit(f"failed cells: {', '.join(failed)} (see {args.out / 'tables.md'})")


if __name__ == "__main__":
    main()
