"""How many steps would a learner need to reach a target accuracy? A fitted learning
curve, checked against the points it did not see.

Fits the saturating power law ``val_accuracy(s) = a − b · s^(−c)`` (``s`` optimizer
steps; ``a`` the asymptote, ``b > 0``, ``0 < c ≤ 3``) by least squares to the
validation curves (``metrics.csv``) of a group of runs of one recipe (their points
pooled: the seeds' mean curve), from ``--from-step`` on, and reports:

* the fitted ``a, b, c`` and the steps at which the curve crosses ``--target``
  (``inf`` when the asymptote is below it);
* the spread over the runs: the same fit on every bootstrap resample of the group's
  runs (``--samples``; the percentile interval of ``a`` and of the crossing step);
* **a check of the extrapolation itself**: the fit on the steps up to ``--holdout``
  only, and its prediction at the group's last step against the observed mean there.
  If that prediction misses, the crossing step is not to be trusted either.

The numbers are **estimates from a curve model**, not bounds: a learning-rate schedule,
more data or another encoder change the curve, and a power law may bend later than the
data show. Command (``results/communication/curves/extrapolation.{json,md}``)::

    python benchmarks/curve_extrapolation.py cnn=RUNS/cnn-s0,RUNS/cnn-s1,RUNS/cnn-s2 \\
        geognn=RUNS/geognn-s0,RUNS/geognn-s1,RUNS/geognn-s2 \\
        --target 0.75 --out results/communication/curves

A group may be a single run (no spread), e.g. the long run of ``run.sh`` to 15,000
steps, to compare its later points with what the short runs' fit predicted.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import curve_fit


def power_law(steps: np.ndarray, a: float, b: float, c: float) -> np.ndarray:
    """``a − b · steps^(−c)`` (steps > 0)."""
    return a - b * np.power(steps, -c)


def read_curve(run: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(steps, val_accuracy)`` of a run's ``metrics.csv``."""
    with (run / "metrics.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    return (
        np.array([float(r["step"]) for r in rows]),
        np.array([float(r["val_accuracy"]) for r in rows]),
    )


def fit(steps: np.ndarray, acc: np.ndarray) -> tuple[float, float, float]:
    """Least-squares ``(a, b, c)`` of :func:`power_law` on the points."""
    p0 = (float(acc.max()) + 0.02, 1.0, 0.5)
    params, _ = curve_fit(
        power_law,
        steps,
        acc,
        p0=p0,
        bounds=([0.0, 0.0, 1e-3], [1.0, 1e3, 3.0]),
        maxfev=20000,
    )
    return tuple(float(p) for p in params)


def crossing(a: float, b: float, c: float, target: float) -> float:
    """Steps at which :func:`power_law` reaches ``target`` (``inf`` if never)."""
    if a <= target:
        return math.inf
    return float((b / (a - target)) ** (1.0 / c))


def pooled(curves: list[tuple[np.ndarray, np.ndarray]], low: float, high: float):
    steps = np.concatenate([s[(s >= low) & (s <= high)] for s, _ in curves])
    acc = np.concatenate([a[(s >= low) & (s <= high)] for s, a in curves])
    return steps, acc


def analyse(
    curves: list[tuple[np.ndarray, np.ndarray]],
    target: float,
    from_step: float,
    holdout: float,
    samples: int,
    seed: int,
    predict: tuple[float, ...] = (),
) -> dict:
    """The fit, its spread over the runs and the holdout check of one group."""
    last = min(float(s.max()) for s, _ in curves)
    a, b, c = fit(*pooled(curves, from_step, math.inf))
    out = {
        "runs": len(curves),
        "last_step": last,
        "fit": {
            "a": a,
            "b": b,
            "c": c,
            "steps_to_target": crossing(a, b, c, target),
            "predicted": {f"{x:.0f}": float(power_law(np.array([x]), a, b, c)[0]) for x in predict},
        },
    }
    observed = float(np.mean([acc[np.argmin(np.abs(s - last))] for s, acc in curves]))
    if holdout < last:
        ha, hb, hc = fit(*pooled(curves, from_step, holdout))
        predicted = float(power_law(np.array([last]), ha, hb, hc)[0])
        out["holdout"] = {
            "fit_up_to_step": holdout,
            "a": ha,
            "predicted_at_last_step": predicted,
            "observed_at_last_step": observed,
            "error": predicted - observed,
            "steps_to_target": crossing(ha, hb, hc, target),
        }
    if len(curves) > 1:
        rng = np.random.default_rng(seed)
        asym, cross = [], []
        for _ in range(samples):
            pick = rng.integers(0, len(curves), len(curves))
            try:
                ra, rb, rc = fit(*pooled([curves[i] for i in pick], from_step, math.inf))
            except RuntimeError:
                continue
            asym.append(ra)
            cross.append(crossing(ra, rb, rc, target))
        out["spread"] = {
            "resamples": len(asym),
            "a": [float(np.percentile(asym, 2.5)), float(np.percentile(asym, 97.5))],
            "steps_to_target": [
                float(np.percentile(cross, 2.5)),
                float(np.percentile(cross, 97.5)),
            ],
        }
    return out


def _fmt_steps(x: float) -> str:
    return "never (asymptote below target)" if math.isinf(x) else f"{x:,.0f}"


def markdown(result: dict) -> str:
    """The report table."""
    t = result["target"]
    lines = [
        f"Fitted `val_accuracy = a − b·steps^(−c)` (from step {result['from_step']:.0f}); "
        f"steps to validation accuracy {t}: an estimate from the curve model, not a bound.",
        "",
        "| group | runs | last step | asymptote a [runs resampled] | steps to target "
        "[runs resampled] | holdout: fit ≤ step, predicted vs observed at last step "
        "| predicted val accuracy at steps |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, g in result["groups"].items():
        f, s, h = g["fit"], g.get("spread"), g.get("holdout")
        a_ci = f" [{s['a'][0]:.3f}, {s['a'][1]:.3f}]" if s else ""
        x_ci = (
            f" [{_fmt_steps(s['steps_to_target'][0])}, {_fmt_steps(s['steps_to_target'][1])}]"
            if s
            else ""
        )
        hold = (
            f"≤ {h['fit_up_to_step']:.0f}: {h['predicted_at_last_step']:.3f} vs "
            f"{h['observed_at_last_step']:.3f} ({h['error']:+.3f})"
            if h
            else "—"
        )
        pred = ", ".join(f"{k}: {v:.3f}" for k, v in f["predicted"].items()) or "—"
        lines.append(
            f"| {name} | {g['runs']} | {g['last_step']:.0f} | {f['a']:.3f}{a_ci} | "
            f"{_fmt_steps(f['steps_to_target'])}{x_ci} | {hold} | {pred} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("groups", nargs="+", help="NAME=RUN[,RUN...]")
    parser.add_argument("--target", type=float, default=0.75)
    parser.add_argument("--from-step", type=float, default=500.0)
    parser.add_argument("--holdout", type=float, default=1500.0)
    parser.add_argument("--samples", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--predict", default="5000,10000,15000", help="steps at which to report the fit"
    )
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    groups = {}
    for spec in args.groups:
        name, sep, runs = spec.partition("=")
        if not sep or not runs:
            parser.error(f"group must be NAME=RUN[,RUN...], got {spec!r}")
        curves = [read_curve(Path(r)) for r in runs.split(",")]
        groups[name] = analyse(
            curves,
            args.target,
            args.from_step,
            args.holdout,
            args.samples,
            args.seed,
            tuple(float(x) for x in args.predict.split(",") if x),
        )
        groups[name]["run_dirs"] = runs.split(",")
    result = {
        "target": args.target,
        "from_step": args.from_step,
        "model": "val_accuracy = a - b * steps**(-c)",
        "groups": groups,
        "command": "python benchmarks/curve_extrapolation.py " + " ".join(sys.argv[1:]),
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "extrapolation.json").write_text(json.dumps(result, indent=1) + "\n")
    (out / "extrapolation.md").write_text(markdown(result))
    print(markdown(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
