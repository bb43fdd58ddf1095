"""The closed-loop table of issue 29: policies on the same test worlds, with the failure
anatomy (:mod:`mrpp_agents.bench.closed_loop_table`).

Command (one table per data set; the test worlds are the data set's env config)::

    python benchmarks/closed_loop_table.py --data DATA --maps 200 --seed 0 \\
        --arm expert=expert --arm greedy-safe=greedy-safe \\
        --arm BC=RUNS/cnn-s0,RUNS/cnn-s1,RUNS/cnn-s2 --arm DAgger=DRUNS/s0,DRUNS/s1,DRUNS/s2 \\
        --baseline BC --pair DAgger+trail:DAgger --out results/closed_loop/walls-grid

``--arm LABEL=P1,P2,...``: the policies of one arm (run folders, the training seeds of
one recipe, or registry names); ``--baseline B``: every other arm − B; ``--pair C:B``: a
further difference C − B. Writes ``table.json`` (every seed's numbers, the
differences with their intervals) and ``table.md``; the named policies' episodes are
cached in ``OUT/cache``, the runs' in their folders. Run with ``OMP_NUM_THREADS=1``
beside other jobs.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from mrpp_agents.bench.closed_loop_table import closed_loop_table, markdown
from mrpp_env.datasets import DatasetReader


def parse_arm(text: str) -> tuple[str, list[str]]:
    """``"LABEL=P1,P2"`` → ``("LABEL", ["P1", "P2"])`` (a clear error otherwise)."""
    label, sep, policies = text.partition("=")
    names = [p for p in policies.split(",") if p]
    if not sep or not label or not names:
        raise argparse.ArgumentTypeError(f"--arm must be LABEL=POLICY[,POLICY...], got {text!r}")
    return label, names


def parse_pair(text: str) -> tuple[str, str]:
    """``"CAND:BASE"`` → ``("CAND", "BASE")`` (a clear error otherwise)."""
    cand, sep, base = text.partition(":")
    if not sep or not cand or not base:
        raise argparse.ArgumentTypeError(f"--pair must be CANDIDATE:BASELINE, got {text!r}")
    return cand, base


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", required=True, help="data set whose env config is tested")
    parser.add_argument("--arm", type=parse_arm, action="append", required=True)
    parser.add_argument("--baseline", default=None, help="every other arm minus this one")
    parser.add_argument(
        "--pair",
        type=parse_pair,
        action="append",
        default=[],
        help="CAND:BASE, a further difference",
    )
    parser.add_argument("--maps", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    arms = dict(args.arm)
    if len(arms) != len(args.arm):
        parser.error("--arm labels must be unique")
    out = Path(args.out)
    config = DatasetReader(args.data).config
    table = closed_loop_table(
        arms,
        config,
        args.maps,
        args.seed,
        out / "cache",
        args.baseline,
        args.samples,
        True,
        args.pair,
    )
    table["data"] = str(args.data)
    table["command"] = "python benchmarks/closed_loop_table.py " + " ".join(sys.argv[1:])
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.json").write_text(json.dumps(table, indent=1) + "\n")
    (out / "table.md").write_text(markdown(table))
    print(markdown(table))
    return 0


if __name__ == "__main__":
    sys.exit(main())
