"""The information ceiling of a data set (or of a candidate configuration).

Commands (the figures in ``mrpp_env/datasets/families.py`` and ``docs/datasets.md``)::

    python benchmarks/dataset_ceiling.py walls-grid --snapshots 1000 --labels 3000
    python benchmarks/dataset_ceiling.py complex-grid --snapshots 400 --labels 1200 \\
        --set n_obstacles=40 --set "obstacle_lengths=[3,4,5]" --set grid_spacing=2.0 \\
        --set goal_observation=exact                       # a screened candidate

Generates the data set (seed ``--seed``, into ``--out``, resumable) with the given
``EnvConfig`` overrides as its base config, then relabels up to ``--labels`` test robots
under every knowledge (own / 1-hop / 2-hop / full) and goal (exact / observed) and prints
the agreement with 95 % intervals over worlds and the paired headroom
(:mod:`mrpp_env.datasets.ceiling`). ``--json PATH`` writes the report.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from mrpp_env import EnvConfig
from mrpp_env.datasets import DATASETS, generate_dataset
from mrpp_env.datasets.ceiling import information_ceiling
from mrpp_env.datasets.stats import ceiling_markdown


def _override(text: str) -> tuple[str, object]:
    key, _, raw = text.partition("=")
    try:
        value = json.loads(raw)
    except ValueError:
        value = raw
    return key, tuple(value) if isinstance(value, list) else value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", choices=sorted(DATASETS))
    parser.add_argument("--snapshots", type=int, default=1000)
    parser.add_argument("--labels", type=int, default=3000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--set", type=_override, action="append", default=[], metavar="K=V")
    parser.add_argument("--out", type=Path, default=None, help="data set folder (default: temp)")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    base = EnvConfig().replace(**dict(args.set))
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp) / args.dataset
        generate_dataset(
            args.dataset,
            args.snapshots,
            out,
            seed=args.seed,
            workers=args.workers,
            base_config=base,
            progress=True,
        )
        report = information_ceiling(out, "test", labels=args.labels, seed=args.seed, progress=True)
    print("\n".join(ceiling_markdown(report.to_json())))
    if args.json:
        args.json.write_text(json.dumps(report.to_json(), indent=1) + "\n")


if __name__ == "__main__":
    main()
