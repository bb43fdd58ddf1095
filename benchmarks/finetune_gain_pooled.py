"""The recipe gain of ``finetune_gain.py`` pooled over several test sets.

    python benchmarks/finetune_gain_pooled.py results/finetune_gain/cnn_recipe \
        results/finetune_gain/cnn_recipe_test2

Each argument is a ``finetune_gain.py`` output directory of the *same* init and seeds,
evaluated on different test worlds (``--test-seed``): a bench folder of the harness
(its ``runs/finetune/<map type>/`` test cells) or one of the layout before it, holding
``eval_bc.json`` (or naming it by ``--bc``) and ``eval_s<seed>.json`` for each seed
(:func:`mrpp_agents.bench.report.finetune_gain.load_test_set`; episode records read by
:func:`mrpp_agents.bench.paired.load_episodes`). Prints, per directory and for all maps
together, the mean over seeds of the paired difference fine-tuned − BC with its 95 %
two-level bootstrap interval (:func:`mrpp_agents.bench.report.finetune_gain.
recipe_gain`, the recipe comparison cell's statistic: each resample draws the maps,
shared by BC and every seed, and the training seeds; a seed's network is the same on
every test set), in points. Writes nothing.

Why pool: a 200-map interval on SR is about ±1 point, the size of the gains
measured; two independent 200-map test sets pooled narrow it by about √2. Report each
set alone too: the first set (seed 0) also ranked the candidate recipes, so only the
later ones are untouched by that selection.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from mrpp_agents.bench.report.finetune_gain import load_test_set, recipe_gain

SHOWN = ("success_rate", "all_success_rate", "flowtime_increase_success")
"""Rates, in points (collisions stay 0 inside the safe execution; see finetune_gain.py)."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dirs", type=Path, nargs="+", help="finetune_gain.py --out dirs")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument(
        "--bc", type=Path, nargs="*", default=None, help="eval_bc.json per dir (if elsewhere)"
    )
    args = parser.parse_args()
    if args.bc is not None and len(args.bc) != len(args.dirs):
        raise SystemExit(f"--bc: {len(args.bc)} files for {len(args.dirs)} directories")
    sets = [
        load_test_set(out, args.seeds, args.bc[i] if args.bc else None)
        for i, out in enumerate(args.dirs)
    ]
    pooled_bc = [r for bc, _ in sets for r in bc]
    pooled_runs = [[r for _, runs in sets for r in runs[k]] for k in range(len(args.seeds))]
    rows = [(str(out), *s) for out, s in zip(args.dirs, sets, strict=True)]
    rows.append(("pooled", pooled_bc, pooled_runs))
    print("| test set | maps | " + " | ".join(f"Δ {m} (points)" for m in SHOWN) + " |")
    print("|---" * (len(SHOWN) + 2) + "|")
    for name, bc, runs in rows:
        gain = recipe_gain(bc, runs)
        cells = []
        for metric in SHOWN:
            value, lo, hi = (100 * x for x in gain[metric])
            cells.append(f"{value:+.1f} [{lo:+.1f}, {hi:+.1f}]")
        print(f"| {name} | {len(bc)} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
