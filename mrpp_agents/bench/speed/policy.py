"""Policy speed: training throughput, inference latency, parameters, message bytes.

Command::

    python benchmarks/policy_speed.py [--hops 2] [--device cpu|cuda] [--steps 5] [--json OUT]

For each network (cnn, graphsage, magat, ggnn, geognn; ``--hops`` interaction layers)
on real team snapshots of a freshly generated ``complex-grid`` data set (15 robots,
d = 40; seed 0):

* training throughput — team snapshots/s of forward + backward + Adam on batches of 16
  snapshots (the paper's batch), median over ``--steps`` steps after one warm-up step;
* inference latency per team step — one batched forward of a 15-robot team in eval mode
  (``torch.no_grad``), median of 20;
* decentralised latency per robot — :meth:`PolicyNet.decentralised_forward` of the team
  divided by its robots (each robot encodes its map and runs its own hops on its
  neighbours' messages; a Python-loop reference, an upper bound on the on-robot cost);
* parameters and the bytes a robot sends per step (hops × F × 4 for float32).

CPU runs use all cores torch sees (``torch_threads`` in the details). No targets.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mrpp_env.speed import Figure, SpeedReport, dumps_details
from mrpp_env.validation import check_int

SNAPSHOTS = 40
"""Team snapshots generated for the measurement (one batch of 16 is used)."""


@dataclass(frozen=True)
class PolicySpeedSettings:
    """What :func:`measure` runs (module docstring)."""

    hops: int = 2
    device: str = "cpu"
    steps: int = 5
    seed: int = 0

    def __post_init__(self) -> None:
        check_int("PolicySpeedSettings", "hops", self.hops, 1, 3)
        check_int("PolicySpeedSettings", "steps", self.steps, 1)
        check_int("PolicySpeedSettings", "seed", self.seed, 0)


def _median_seconds(fn: Callable[[], Any], repeats: int, device: Any) -> float:
    import torch

    times = []
    for _ in range(repeats):
        if device.type == "cuda":
            torch.cuda.synchronize()
        start = time.perf_counter()
        fn()
        if device.type == "cuda":
            torch.cuda.synchronize()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def time_network(name: str, hops: int, batch: Any, team: Any, device: Any, steps: int) -> dict:
    """Training, team and decentralised timings of one network (module docstring)."""
    import torch
    import torch.nn.functional as F

    from mrpp_agents.nn import PolicyNet

    torch.manual_seed(0)
    net = PolicyNet(name, hops=hops).to(device)
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3, weight_decay=1e-4)
    batch, team = batch.to(device), team.to(device)

    def train_step() -> None:
        net.train()
        loss = F.cross_entropy(
            net(batch.local_map, batch.edge_index, batch.edge_attr), batch.labels
        )
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    train_step()  # warm-up
    step_s = _median_seconds(train_step, steps, device)
    net.eval()
    with torch.no_grad():
        team_s = _median_seconds(
            lambda: net(team.local_map, team.edge_index, team.edge_attr), 20, device
        )
        dec_s = _median_seconds(
            lambda: net.decentralised_forward(team.local_map, team.edge_index, team.edge_attr),
            3,
            device,
        )
    return {
        "model": name,
        "hops": net.hops,
        "parameters": net.num_parameters(),
        "message_bytes_per_step": net.message_bytes_per_step(),
        "train_snapshots_per_s": batch.num_teams / step_s,
        "train_step_ms": step_s * 1e3,
        "team_inference_ms": team_s * 1e3,
        "decentralised_ms_per_robot": dec_s * 1e3 / team.num_nodes,
    }


def measure(settings: PolicySpeedSettings = PolicySpeedSettings()) -> dict[str, Any]:
    """Run the benchmark; returns its details (``rows``: one per network)."""
    import torch

    from mrpp_agents.data import collate_teams, make_loader
    from mrpp_agents.nn import NETWORKS
    from mrpp_env.datasets import generate_dataset

    device = torch.device(settings.device)
    with tempfile.TemporaryDirectory() as root:
        generate_dataset("complex-grid", SNAPSHOTS, root, seed=settings.seed, progress=False)
        loader = make_loader(root, "train", batch_size=16, shuffle=False)
        batch = next(iter(loader))
        team = collate_teams([loader.dataset[0]])
    rows = []
    for name in NETWORKS:
        rows.append(time_network(name, settings.hops, batch, team, device, settings.steps))
        print(f"{name}: {rows[-1]['train_snapshots_per_s']:.1f} training snapshots/s", flush=True)
    return {
        "device": str(device),
        "hops": settings.hops,
        "steps": settings.steps,
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "batch": {"teams": batch.num_teams, "robots": batch.num_nodes, "edges": batch.num_edges},
        "rows": rows,
    }


def figures(details: dict[str, Any]) -> tuple[Figure, ...]:
    """Headline figures of ``details``: per network, parameters, message bytes, training
    throughput, team and decentralised latency (no targets)."""
    out = []
    for r in details["rows"]:
        subject = r["model"] if r["model"] == "cnn" else f"{r['model']}, {r['hops']} hops"
        out += [
            Figure(subject, "parameters", float(r["parameters"])),
            Figure(subject, "message bytes/step", float(r["message_bytes_per_step"])),
            Figure(subject, "training snapshots/s", r["train_snapshots_per_s"]),
            Figure(subject, "team inference ms", r["team_inference_ms"]),
            Figure(subject, "decentralised ms/robot", r["decentralised_ms_per_robot"]),
        ]
    return tuple(out)


def report(details: dict[str, Any]) -> SpeedReport:
    note = f"device {details['device']}"
    if "torch_threads" in details:
        note += f", {details['torch_threads']} torch threads"
    return SpeedReport("policy", figures(details), dumps_details(details), (note,))


def main(argv: Sequence[str] | None = None, prog: str | None = None) -> int:
    """Exit 0 on success; 2 on bad arguments."""
    d = PolicySpeedSettings()
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument("--hops", type=int, default=d.hops)
    parser.add_argument("--device", default=d.device)
    parser.add_argument("--steps", type=int, default=d.steps, help="timed training steps")
    parser.add_argument("--seed", type=int, default=d.seed)
    parser.add_argument("--json", type=Path, default=None, help="write the report here")
    args = parser.parse_args(argv)
    try:
        settings = PolicySpeedSettings(args.hops, args.device, args.steps, args.seed)
    except ValueError as error:
        parser.error(str(error))
    result = report(measure(settings))
    print("\n" + result.format_text())
    if args.json is not None:
        result.write_json(args.json)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main(prog="python -m mrpp_agents.bench.speed.policy"))
