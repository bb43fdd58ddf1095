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

CPU runs use all cores torch sees (``torch.get_num_threads()`` is printed).
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time

import torch
import torch.nn.functional as F

from mrpp_agents.data import collate_teams, make_loader
from mrpp_agents.nn import NETWORKS, PolicyNet
from mrpp_env.datasets import generate_dataset


def _median_seconds(fn, repeats: int, device: torch.device) -> float:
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


def measure(name: str, hops: int, batch, team, device: torch.device, steps: int) -> dict:
    torch.manual_seed(0)
    net = PolicyNet(name, hops=hops).to(device)
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3, weight_decay=1e-4)
    batch, team = batch.to(device), team.to(device)

    def train_step() -> None:
        net.train()
        logits = net(batch.local_map, batch.edge_index, batch.edge_attr)
        loss = F.cross_entropy(logits, batch.labels)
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hops", type=int, default=2)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--steps", type=int, default=5, help="timed training steps")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    device = torch.device(args.device)
    with tempfile.TemporaryDirectory() as root:
        generate_dataset("complex-grid", 40, root, seed=0, progress=False)
        loader = make_loader(root, "train", batch_size=16, shuffle=False)
        batch = next(iter(loader))
        team = collate_teams([loader.dataset[0]])
    print(
        f"policy_speed: hops {args.hops}, device {device}, torch {torch.__version__}, "
        f"{torch.get_num_threads()} threads; batch {batch.num_teams} snapshots / "
        f"{batch.num_nodes} robots / {batch.num_edges} edges"
    )
    header = (
        f"{'model':<10} {'params':>9} {'msg B/step':>10} {'train snap/s':>13} "
        f"{'step ms':>8} {'team ms':>8} {'dec ms/robot':>13}"
    )
    print(header)
    print("-" * len(header))
    rows = []
    for name in NETWORKS:
        row = measure(name, args.hops, batch, team, device, args.steps)
        rows.append(row)
        print(
            f"{name:<10} {row['parameters']:>9,} {row['message_bytes_per_step']:>10} "
            f"{row['train_snapshots_per_s']:>13.1f} {row['train_step_ms']:>8.1f} "
            f"{row['team_inference_ms']:>8.2f} {row['decentralised_ms_per_robot']:>13.2f}",
            flush=True,
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"device": str(device), "hops": args.hops, "rows": rows}, f, indent=1)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
