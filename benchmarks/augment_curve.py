"""Training curves of behaviour-cloning runs side by side (e.g. ``--augment none`` vs
``d4``): train / validation accuracy against optimizer steps, and each run's test score.

Reads each run directory's ``metrics.csv`` (one row per epoch), ``progress.json`` and,
when the run has finished, ``test_metrics.json``; writes ``curves.json`` (every number,
each run's training settings and data set), ``curves.md`` (a table) and ``curves.png``
(when matplotlib is installed). A run still in progress is reported as far as it got,
marked ``"finished": false``.

The measurement of ``results/augment_walls/`` (a walls-grid data set of 10,000
snapshots, CNN, 3,000 steps, seed 0; see its REPORT.md)::

    mrpp generate --dataset walls-grid --snapshots 10000 --out DATA --seed 0
    mrpp train --model cnn --data DATA --out RUNS/none --epochs 30 --iterations 100 \\
        --amp on --channels-last on --threads 1 --seed 0 --augment none
    mrpp train ... --out RUNS/d4 --augment d4      # the same, augmented
    python benchmarks/augment_curve.py none=RUNS/none d4=RUNS/d4 --out results/augment_walls

(rerun a ``mrpp train`` command with ``--resume`` to continue an interrupted run).
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path
from typing import Any

from mrpp_agents.runs.checkpoint import read_json

CURVE_COLUMNS = ("epoch", "step", "lr", "train_loss", "train_accuracy", "val_loss", "val_accuracy")


def read_run(run_dir: Path) -> dict[str, Any]:
    """One run's curve (``metrics.csv`` rows as numbers), settings and test score."""
    with (run_dir / "metrics.csv").open(newline="") as f:
        rows = [{k: float(row[k]) for k in CURVE_COLUMNS} for row in csv.DictReader(f)]
    config = read_json(run_dir / "config.json", "run config")
    test_file = run_dir / "test_metrics.json"
    test = read_json(test_file, "test metrics") if test_file.is_file() else None
    best = max(rows, key=lambda r: r["val_accuracy"]) if rows else None
    return {
        "run_dir": str(run_dir),
        "training": config["training"],
        "model": config["model"],
        "data": {k: v for k, v in config["data"].items() if k != "root"},
        "finished": test is not None,
        "curve": rows,
        "best_val": best,
        "test": test,
    }


def table(runs: dict[str, dict[str, Any]]) -> str:
    """Markdown: validation (train) accuracy per step for every run, then the best
    validation epoch and the test score of each."""
    names = list(runs)
    steps = sorted({int(r["step"]) for run in runs.values() for r in run["curve"]})
    lines = [
        "| step | " + " | ".join(f"{n} val (train)" for n in names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for step in steps:
        cells = []
        for n in names:
            row = next((r for r in runs[n]["curve"] if int(r["step"]) == step), None)
            cells.append(f"{row['val_accuracy']:.3f} ({row['train_accuracy']:.3f})" if row else "")
        lines.append(f"| {step} | " + " | ".join(cells) + " |")
    lines += ["", "| run | best val (step) | test accuracy | test within 2 cm | finished |"]
    lines.append("|---|---|---|---|---|")
    for n in names:
        run, best, test = runs[n], runs[n]["best_val"], runs[n]["test"] or {}
        lines.append(
            f"| {n} | {best['val_accuracy']:.3f} ({int(best['step'])}) | "
            f"{_fmt(test.get('test_accuracy'))} | {_fmt(test.get('test_accuracy_2cm'))} | "
            f"{'yes' if run['finished'] else 'no'} |"
        )
    return "\n".join(lines) + "\n"


def _fmt(value: Any) -> str:
    return f"{value:.3f}" if isinstance(value, (int, float)) else "—"


def plot(runs: dict[str, dict[str, Any]], path: Path) -> bool:
    """``curves.png``: train (dashed) and validation accuracy against steps; False
    when matplotlib is not installed."""
    try:
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, run in runs.items():
        steps = [r["step"] for r in run["curve"]]
        (line,) = ax.plot(steps, [r["val_accuracy"] for r in run["curve"]], label=f"{name} val")
        ax.plot(
            steps,
            [r["train_accuracy"] for r in run["curve"]],
            "--",
            color=line.get_color(),
            label=f"{name} train",
        )
    ax.set_xlabel("optimizer steps")
    ax.set_ylabel("accuracy")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", metavar="NAME=RUN_DIR", help="runs to compare")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    args = parser.parse_args()
    runs = {}
    for spec in args.runs:
        name, sep, path = spec.partition("=")
        if not sep or not name or not path:
            parser.error(f"runs: expected NAME=RUN_DIR, got {spec!r}")
        runs[name] = read_run(Path(path))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "curves.json").write_text(json.dumps(runs, indent=1, sort_keys=True) + "\n")
    text = table(runs)
    (args.out / "curves.md").write_text(text)
    plot(runs, args.out / "curves.png")
    print(text)


if __name__ == "__main__":
    main()
