"""Does PPO fine-tuning improve a behaviour-cloned policy in closed loop? Paired, seeded.

Command (the README's figures)::

    python benchmarks/finetune_gain.py --init geognn-pretrained --seeds 0 1 2 \\
        --test-maps 200 --out bench/finetune_gain/geognn

A thin wrapper of the bench harness: it builds the ``finetune-gain`` preset from the
flags (:class:`mrpp_agents.bench.experiments.FinetuneGain`) and runs it into ``--out``
(``mrpp bench --preset finetune-gain --out DIR`` runs the defaults below):

1. For each ``--seeds`` entry, :func:`mrpp_agents.rl.finetune` from ``--init`` for
   ``--timesteps`` team steps on ``--map-type`` worlds, with the
   :class:`~mrpp_agents.rl.FinetuneConfig` defaults except the flags given
   (``--lr``, ``--ent-coef``, ``--advantages``, ``--shield-rollouts``,
   ``--eval-every``, ``--eval-maps``, and any field as ``--set FIELD=JSON``, e.g.
   ``--set clip_range=0.2 n_epochs=10``). Validation (seed 1 worlds) picks ``best.pt``;
   step 0 is BC, so a run that never beats BC on validation deploys BC (its test cell
   then evaluates BC's weights again).
2. Evaluates BC once and every run's ``best.pt`` on the same ``--test-maps`` *test*
   worlds (seed ``--test-seed``, default 0, never used for selection), inside the safe
   sequential execution, as ``mrpp evaluate`` does.
3. The paired difference fine-tuned − BC per seed (same maps in every resample: one
   network per side, so the harness's two-level bootstrap is the paired one over maps,
   generator seed ``--test-seed``), and the *recipe's* gain: the mean over seeds of the
   paired difference, with the two-level bootstrap of :mod:`mrpp_agents.bench.bootstrap`
   (each resample draws the test maps, the same for BC and every seed, and the training
   seeds; generator seed 0).

Every step is a typed, resumable harness cell (``OUT/cells/``, ``OUT/runs/``): a rerun
skips what finished, and unfinished fine-tuning runs resume. A folder belongs to one set
of flags: its cells are bound to the preset they ran with, so changing a flag on an
existing ``--out`` reruns its cells (a finished fine-tuning run with the same settings
resumes at once; one whose settings a resume cannot take fails, naming the setting).
Writes ``results.json``, ``tables.md``, ``finetune_gain.json`` and ``finetune_gain.md``
(the table printed at the end) into ``--out`` (:mod:`mrpp_agents.bench.report.
finetune_gain`). ``--workers``: cells run at once (in processes; each cell's evaluation
runs in one, with one torch thread).

``--rerender`` rewrites ``--out``'s report without training or evaluating: in a harness
folder, from its cell records; in a folder of the layout written before the harness
(``finetune_gain.json`` beside ``eval_bc.json`` and ``eval_s<seed>.json``, e.g.
``results/finetune_gain/*/``), the recipe gain is recomputed from the cached
evaluations (``--bc-eval FILE`` names BC's evaluation when ``--out`` has no
``eval_bc.json``; BC's summary and every seed's paired difference must match the
report's).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import fields
from pathlib import Path

from mrpp_agents.bench.experiments import FinetuneGain
from mrpp_agents.bench.harness import run_bench
from mrpp_agents.bench.presets import Preset
from mrpp_agents.bench.report import write_report
from mrpp_agents.bench.report.finetune_gain import (
    REPORT_FILE,
    finetune_table,
    rerender_legacy,
)
from mrpp_agents.bench.results import BenchResults, folder_records
from mrpp_agents.rl.config import FinetuneConfig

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


def preset_of(args: argparse.Namespace) -> Preset:
    """The ``finetune-gain`` preset of the command line."""
    shield = {"auto": None, "on": True, "off": False}[args.shield_rollouts]
    config = FinetuneConfig(
        timesteps=args.timesteps,
        map_type=args.map_type,
        learning_rate=args.lr,
        ent_coef=args.ent_coef,
        advantages=args.advantages,
        shield_rollouts=shield,
        eval_every=args.eval_every,
        eval_maps=args.eval_maps,
        **config_overrides(args.set),
    )
    gain = FinetuneGain(init=str(args.init), config=config, seeds=tuple(args.seeds),
                        test_maps=args.test_maps, test_seed=args.test_seed)  # fmt: skip
    return Preset(name="finetune-gain", tables=("finetune",), finetune=gain)


def rerender(out: Path, bc_eval: Path | None) -> dict:
    """Rewrite ``out``'s report (module docstring); returns it."""
    if not (out / "results.json").is_file():
        return rerender_legacy(out, bc_eval)
    saved = BenchResults.load(out / "results.json")
    records, unreadable = folder_records(out, saved.preset)
    fresh = BenchResults(**{**saved.__dict__, "records": records, "unreadable": unreadable})
    write_report(fresh, out)
    return json.loads((out / REPORT_FILE).read_text())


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
    parser.add_argument("--workers", type=int, default=2, help="cells run at once (processes)")
    parser.add_argument("--out", type=Path, default=Path("bench/finetune_gain"))
    parser.add_argument(
        "--rerender",
        action="store_true",
        help="only rewrite --out's finetune_gain.json from its records or cached eval files",
    )
    parser.add_argument("--bc-eval", type=Path, help="with --rerender: BC's eval file")
    args = parser.parse_args()
    if args.rerender:
        print(finetune_table(rerender(args.out, args.bc_eval)))
        return
    results = run_bench(preset_of(args), out=args.out, workers=args.workers)
    failed = [c["key"] for c in results["cells"] if c.get("status") == "failed"]
    report = args.out / REPORT_FILE
    if report.is_file():
        print(finetune_table(json.loads(report.read_text())))
        print(f"\nwrote {report}")
    if failed:
        raise SystemExit(f"failed cells: {', '.join(failed)} (see {args.out / 'tables.md'})")


if __name__ == "__main__":
    main()
