"""DAgger at a budget that can answer (issue 29, item 2): one DAgger run per BC seed,
rounds until validation stops rising, paired with BC on the same test worlds.

Commands (the protocol: :mod:`mrpp_agents.bench.dagger_budget`; every step resumes)::

    # one DAgger run per BC seed (seed k from the k-th --init), each to its stop
    python benchmarks/dagger_budget.py run --data DATA --init RUNS/cnn-s0 --out DRUNS/cnn-s0 --seed 0
    # its step control: BC continued for the same rounds and steps on the expert data alone
    python benchmarks/dagger_budget.py run --data DATA --init RUNS/cnn-s0 --out CRUNS/cnn-s0 --seed 0 \\
        --step-control-of DRUNS/cnn-s0
    # DAgger - BC on the test worlds of the data set's env config
    python benchmarks/dagger_budget.py compare --data DATA \\
        --bc RUNS/cnn-s0 RUNS/cnn-s1 RUNS/cnn-s2 --dagger DRUNS/cnn-s0 DRUNS/cnn-s1 DRUNS/cnn-s2 \\
        --out results/dagger_budget/walls-grid

One comparison per data set: the test worlds are the data set's env config (its map
type, obstacles, placement and observation options), the ones the networks were trained
for; for ``complex`` worlds, run it with ``complex-random`` data and BC runs trained on it.

``run`` prints the stop reason; ``compare`` writes ``dagger_budget.json`` (every round
of every run, the differences with their intervals) and ``dagger_budget.md``. Run with
``OMP_NUM_THREADS=1`` beside other jobs. ``--min-aggregate``, ``--patience``,
``--episodes-per-round``, ``--steps-per-round``, ``--val-maps``, ``--test-maps`` change
the budget (the defaults are the issue's minimum: 20,000 aggregated snapshots, 50
validation worlds, 200 test worlds).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from mrpp_agents.bench.dagger_budget import DaggerBudget, compare, extend_run, step_control
from mrpp_env.datasets import DatasetReader

_FLAGS = (
    "episodes_per_round",
    "steps_per_round",
    "val_maps",
    "min_aggregate",
    "patience",
    "max_rounds",
    "test_maps",
)


def budget_of(args: argparse.Namespace) -> DaggerBudget:
    """The :class:`DaggerBudget` of the command line (defaults where not given)."""
    given = {k: getattr(args, k) for k in _FLAGS if getattr(args, k) is not None}
    return DaggerBudget(**given)


def markdown(result: dict) -> str:
    """The report's tables: each run's rounds, and DAgger − BC per test sample."""
    lines = ["# DAgger − BC (`benchmarks/dagger_budget.py`)", ""]
    lines += [f"Budget: `{json.dumps(result['budget'])}`", ""]
    lines += [
        "| run | rounds | aggregate | val SR per round | best | stop |",
        "|---|---|---|---|---|---|",
    ]
    for run in result["dagger"]:
        rows = run["rounds"]
        srs = " ".join(f"{float(r['val_success_rate']):.3f}" for r in rows)
        best = max((int(r["round"]) for r in rows if r["best"] == "True"), default=None)
        lines.append(
            f"| `{run['run']}` | {rows[-1]['round'] if rows else 0} | "
            f"{rows[-1]['aggregate_snapshots'] if rows else '—'} | {srs} | {best} | {run['stop']} |"
        )
    for label, test in result["tests"].items():
        lines += ["", f"## {label}: {test['maps']} worlds, seeds {test['seeds']}", ""]
        lines += ["| metric | DAgger − BC | 95 % interval |", "|---|---|---|"]
        for name, d in test["dagger - bc"].items():
            lines.append(
                f"| {name} | {d['value']:+.4f} | [{d['ci_low']:+.4f}, {d['ci_high']:+.4f}] |"
            )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="one DAgger run from a BC run, to its stop")
    run.add_argument("--init", required=True)
    run.add_argument("--out", required=True)
    run.add_argument("--seed", type=int, required=True)
    run.add_argument("--workers", type=int, default=1)
    run.add_argument(
        "--step-control-of",
        metavar="DRUN",
        default=None,
        help="run the step control of this finished DAgger run (same rounds, steps and "
        "validation on the expert data alone); --init and --seed as for DRUN",
    )
    cmp_ = sub.add_parser("compare", help="DAgger - BC on the test worlds")
    cmp_.add_argument("--bc", nargs="+", required=True)
    cmp_.add_argument("--dagger", nargs="+", required=True)
    cmp_.add_argument("--out", required=True)
    for p in (run, cmp_):
        p.add_argument("--data", required=True)
        for name in _FLAGS:
            p.add_argument("--" + name.replace("_", "-"), type=int, default=None)
    args = parser.parse_args(argv)
    budget = budget_of(args)
    config = DatasetReader(args.data).config
    if args.command == "run":
        if args.step_control_of is not None:
            budget = step_control(budget, args.step_control_of)
        rows, reason = extend_run(args.init, args.data, args.out, budget, args.seed, args.workers)
        print(json.dumps({"out": args.out, "rounds": len(rows) - 1, "stop": reason}))
        return 0
    label = str(DatasetReader(args.data).manifest["dataset"])
    result = compare(args.bc, args.dagger, {label: config}, budget, progress=True)
    result["data"] = str(args.data)
    result["env"] = config.to_dict()
    result["command"] = "python benchmarks/dagger_budget.py " + " ".join(sys.argv[1:])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "dagger_budget.json").write_text(json.dumps(result, indent=1) + "\n")
    (out / "dagger_budget.md").write_text(markdown(result))
    print(markdown(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
