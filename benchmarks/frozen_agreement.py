"""Does the frozen-encoder protocol agree with end-to-end training once stage 1 has
communication in the loop? (issue 28, item 6)

    python benchmarks/frozen_agreement.py --data DATA --stage1 RUNS/geognn-s0 \\
        --e2e RUNS --out OUT --report results/communication

Stage 1 is an end-to-end GeoGNN run of the communication comparison (``--stage1``, by
default seed 0's); its encoder's features are cached (:func:`mrpp_agents.frozen.build_cache`)
and the CNN head (mapper only) and the GeoGNN head (2 hops + mapper) are trained on them
at seeds 0, 1, 2 with the ``cpu`` preset's :class:`~mrpp_agents.frozen.HeadConfig`
(1,500 steps, batch 16). Then, on the same test robots, with the two-level bootstrap
(:func:`mrpp_agents.bench.paired.open_loop_difference`):

* frozen GeoGNN head − frozen CNN head (the protocol's answer), and
* end-to-end GeoGNN − end-to-end CNN (the comparison's runs in ``--e2e``, every seed
  that finished).

"Agrees" (the rule fixed before the run): the frozen difference lies inside the 95 %
interval of the end-to-end one. The frozen difference's own interval covers the head
seeds only (one stage-1 encoder), which is why it is compared with the end-to-end
interval and not the other way round. Resumable (finished heads are kept). Output:
``REPORT/frozen_agreement.json``.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from mrpp_agents.bench.communication import ARMS, open_loop_predictions
from mrpp_agents.bench.paired import open_loop_difference
from mrpp_agents.runs.checkpoint import write_json_atomic

HEADS = (("cnn", 2), ("geognn", 2))


def _heads(data: Path, stage1: Path, out: Path, seeds: tuple[int, ...]) -> dict[str, list[Path]]:
    from mrpp_agents.bench.presets import PRESETS
    from mrpp_agents.frozen import build_cache
    from mrpp_agents.frozen.heads import train_head

    cache = out / "cache"
    if not (cache / "cache.json").exists():
        build_cache(stage1, data, cache, progress=False)
    config = PRESETS["cpu"].head
    runs: dict[str, list[Path]] = {}
    for seed in seeds:
        for model, hops in HEADS:
            run = out / f"head-{model}-s{seed}"
            if not (run / "test_metrics.json").exists():
                train_head(model, cache, run, hops=hops, progress=False,
                           config={**config.__dict__, "seed": seed},
                           resume=(run / "last.pt").exists())  # fmt: skip
            runs.setdefault(model, []).append(run)
    return runs


def _predictions(runs: list[Path], data: Path, model: str):
    """Test predictions of each run, cached in its folder (the comparison's files)."""
    arm = ARMS[model]
    return [open_loop_predictions(r, data, arm)[""] for r in runs]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--stage1", type=Path, required=True, help="end-to-end GeoGNN run")
    parser.add_argument("--e2e", type=Path, required=True, help="the comparison's runs folder")
    parser.add_argument("--out", type=Path, required=True, help="cache and head runs")
    parser.add_argument("--report", type=Path, required=True, help="where the JSON goes")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = parser.parse_args(argv)
    heads = _heads(args.data, args.stage1, args.out, tuple(args.seeds))
    e2e = {
        m: sorted(
            p
            for p in args.e2e.iterdir()
            if re.fullmatch(rf"{m}-s\d+", p.name) and (p / "test_metrics.json").exists()
        )
        for m in ("cnn", "geognn")
    }
    frozen, end_to_end = (
        open_loop_difference(_predictions(runs["cnn"], args.data, "cnn"),
                             _predictions(runs["geognn"], args.data, "geognn"))
        for runs in (heads, e2e)
    )  # fmt: skip
    f, e = frozen["accuracy"], end_to_end["accuracy"]
    result = {
        "command": " ".join(["python", "benchmarks/frozen_agreement.py", *sys.argv[1:]]),
        "stage1": str(args.stage1),
        "head_seeds": args.seeds,
        "e2e_runs": {m: [p.name for p in v] for m, v in e2e.items()},
        "frozen_geognn_minus_cnn": frozen,
        "e2e_geognn_minus_cnn": end_to_end,
        "head_test_accuracy": {
            m: [json.loads((r / "test_metrics.json").read_text())["test_accuracy"] for r in v]
            for m, v in heads.items()
        },
        "agrees": bool(e["ci_low"] <= f["value"] <= e["ci_high"]),
    }
    args.report.mkdir(parents=True, exist_ok=True)
    write_json_atomic(result, args.report / "frozen_agreement.json")
    print(json.dumps({k: result[k] for k in ("head_test_accuracy", "agrees")}, indent=1))
    print("frozen", f, "\ne2e", e)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
