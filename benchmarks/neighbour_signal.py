"""Does each GNN hear its neighbours? The edge-drop diagnostic, at init and for trained runs.

Commands::

    python benchmarks/neighbour_signal.py                        # every variant at init
    python benchmarks/neighbour_signal.py --legacy               # also the first release's init
    python benchmarks/neighbour_signal.py --runs geognn-pretrained runs/x   # trained networks
    python benchmarks/neighbour_signal.py --filter               # GeoGNN filter RMS vs distance

For each network: the ratio ``||H(G) - H(no edges)|| / ||H(no edges)||`` of the last
interaction layer's features over the linked robots of real 15-robot grid snapshots
(complex maps, the snapshots of ``--seed``; :mod:`mrpp_agents.evaluation.diagnostics`), median over
snapshots and (at init) over ``--seeds`` initialisation seeds; once with the network in
eval mode ("eval") and once with the encoder's BatchNorm on the snapshot's own statistics
("batch", what the first training steps see). For trained runs also the fraction of
linked robots whose action changes when every edge is dropped. The design brief asks for a
ratio of at least 0.1 for every GNN at init (better 0.3-1). Exit code 0 unless something
crashes; ``--json PATH`` writes every number.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import torch

from mrpp_agents.evaluation.diagnostics import (
    edge_drop_decisions,
    filter_profile,
    grid_snapshots,
    neighbour_signal,
)
from mrpp_agents.nn import LEGACY_LAYER_OPTIONS, PolicyNet
from mrpp_agents.policies.registry import load_policy

VARIANTS: dict[str, tuple[str, dict]] = {
    "graphsage": ("graphsage", {}),
    "magat": ("magat", {}),
    "ggnn": ("ggnn", {}),
    "geognn (bbf-sbf, legendre)": ("geognn", {}),
    "geognn (bbf-sbf, fourier)": ("geognn", {"angular_basis": "fourier"}),
    "geognn (rbf)": ("geognn", {"edge_basis": "rbf"}),
    "geognn (none)": ("geognn", {"edge_basis": "none"}),
}
TARGET = 0.1


def _median(values) -> float:
    values = [v for v in values if not math.isnan(v)]
    return float(np.median(values)) if values else float("nan")


def at_init(teams, hops_list, seeds, legacy: bool) -> list[dict]:
    rows = []
    for label, (name, options) in VARIANTS.items():
        opts = {**LEGACY_LAYER_OPTIONS[name], **options} if legacy else options
        for hops in hops_list:
            row = {"network": label, "init": "legacy" if legacy else "default", "hops": hops}
            for mode, batch in (("eval", False), ("batch", True)):
                per_seed = []
                for seed in seeds:
                    torch.manual_seed(seed)
                    net = PolicyNet(name, hops=hops, **opts)
                    per_seed.append(_median([neighbour_signal(net, t, batch) for t in teams]))
                row[mode] = _median(per_seed)
            rows.append(row)
    return rows


def trained(teams, runs) -> list[dict]:
    rows = []
    for run in runs:
        net = load_policy(run).net
        rows.append(
            {
                "network": str(run),
                "hops": net.hops,
                "eval": _median([neighbour_signal(net, t) for t in teams]),
                "decisions_changed": float(np.mean([edge_drop_decisions(net, t) for t in teams])),
            }
        )
    return rows


def _table(rows, columns) -> str:
    lines = [" | ".join(columns), " | ".join("---" for _ in columns)]
    for row in rows:
        cells = []
        for c in columns:
            v = row.get(c, "")
            cells.append(f"{v:.3f}" if isinstance(v, float) else str(v))
        lines.append(" | ".join(cells))
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hops", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--seeds", type=int, default=3, help="initialisation seeds (default 3)")
    parser.add_argument("--snapshots", type=int, default=3, help="grid snapshots (default 3)")
    parser.add_argument("--seed", type=int, default=0, help="first snapshot world seed")
    parser.add_argument("--legacy", action="store_true", help="also the first release's init")
    parser.add_argument("--runs", nargs="*", default=[], help="run dirs / pretrained names")
    parser.add_argument("--filter", action="store_true", help="GeoGNN filter RMS vs distance")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()

    teams = grid_snapshots(args.snapshots, seed=args.seed)
    out: dict = {"snapshots": args.snapshots, "seed": args.seed, "target": TARGET}
    rows = at_init(teams, args.hops, range(args.seeds), legacy=False)
    if args.legacy:
        rows += at_init(teams, args.hops, range(args.seeds), legacy=True)
    for row in rows:
        row["target_met"] = bool(min(row["eval"], row["batch"]) >= TARGET)
    out["init"] = rows
    print(
        f"## neighbour signal at init (median of {args.seeds} seeds x {args.snapshots} snapshots)"
    )
    print(_table(rows, ["network", "init", "hops", "eval", "batch", "target_met"]))
    if args.runs:
        out["runs"] = trained(teams, args.runs)
        print("\n## trained networks (eval mode)")
        print(_table(out["runs"], ["network", "hops", "eval", "decisions_changed"]))
    if args.filter:
        out["filter"] = filter_profile()
        print("\n## GeoGNN filter RMS over channels vs distance (init, mean of 3 seeds)")
        distances = out["filter"]["distances"]
        cols = ["angular", "cutoff_scale"] + [f"r={r:g}" for r in distances]
        frows = [
            {
                "angular": p["angular"],
                "cutoff_scale": f"{p['cutoff_scale']:g}",
                **{f"r={r:g}": v for r, v in zip(distances, p["rms"])},
            }
            for p in out["filter"]["profiles"]
        ]
        print(_table(frows, cols))
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")
        print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
