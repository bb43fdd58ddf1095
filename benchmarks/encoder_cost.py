"""What an encoder width costs per behaviour-cloning step on this machine.

    python benchmarks/encoder_cost.py [--robots 160] [--steps 20] [--threads 1]

One training step (forward, cross-entropy, backward, Adam) of the CNN and of GeoGNN
(2 hops) on a batch of ``--robots`` robots (16 team snapshots of 10 robots: the
``walls-grid`` batch of the training recipe), with random 3×40×40 local maps and a
random graph of ~3 in-neighbours per robot, for each encoder width of
``--channels``; every configuration is timed in the same process, interleaved round by
round (so a change of machine load hits them alike), and the ratio to the paper's
encoder ``(32, 64, 128)`` is printed. The data loading and augmentation of a real run
are not included (``benchmarks/data_speed.py`` measures them), so a real run's ratio is
smaller. Measured 2026-12-23 on the 2-core development machine (AMD EPYC, AVX2), one
thread, idle: the paper's encoder 0.47 s per CNN step, ``(16, 32, 64)`` 0.13 s (3.6×),
``(8, 16, 32)`` 0.054 s (8.7×) (a CNN-only first version of this loop); with two
training runs busy on the 2 cores (``--steps 4``): CNN 0.72 / 0.29 / 0.056 s (2.5× and
13×), GeoGNN 0.74 / 0.21 / 0.097 s (3.5× and 7.6×). Whole training runs, two side by
side: ~1.2 s per step with the paper's encoder (``results/curves_walls``) and ~0.55 s
with ``(16, 32, 64)`` (``results/communication``), validation included.
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from mrpp_agents.nn import PAPER_ENCODER_CHANNELS, PolicyNet


def _batch(robots: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    maps = torch.rand(robots, 3, 40, 40, generator=g)
    src = torch.randint(0, robots, (3 * robots,), generator=g)
    dst = (src + torch.randint(1, 10, (3 * robots,), generator=g)) % robots
    edge_attr = torch.stack(
        [torch.rand(3 * robots, generator=g) * 5.0, torch.rand(3 * robots, generator=g) * 6.28], 1
    )
    labels = torch.randint(0, 9, (robots,), generator=g)
    return (
        maps.contiguous(memory_format=torch.channels_last),
        torch.stack([src, dst]),
        edge_attr,
        labels,
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--robots", type=int, default=160)
    parser.add_argument("--steps", type=int, default=20, help="timed steps per configuration")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--channels", nargs="+", default=["32,64,128", "16,32,64", "8,16,32"], help="widths"
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    widths = [tuple(int(c) for c in w.split(",")) for w in args.channels]
    maps, edge_index, edge_attr, labels = _batch(args.robots)
    setups = {}
    for model in ("cnn", "geognn"):
        for w in widths:
            torch.manual_seed(0)
            net = PolicyNet(model, hops=2, encoder_channels=w).to(memory_format=torch.channels_last)
            setups[(model, w)] = (net, torch.optim.Adam(net.parameters(), 1e-3))

    def step(net, opt) -> None:
        loss = torch.nn.functional.cross_entropy(net(maps, edge_index, edge_attr), labels)
        opt.zero_grad()
        loss.backward()
        opt.step()

    times = {key: [] for key in setups}
    for net, opt in setups.values():  # warm-up
        step(net, opt)
    for _ in range(args.steps):  # interleaved rounds
        for key, (net, opt) in setups.items():
            t = time.perf_counter()
            step(net, opt)
            times[key].append(time.perf_counter() - t)
    rows = []
    for (model, w), ts in times.items():
        median = sorted(ts)[len(ts) // 2]
        paper = (
            sorted(times[(model, PAPER_ENCODER_CHANNELS)])[len(ts) // 2]
            if ((model, PAPER_ENCODER_CHANNELS) in times)
            else float("nan")
        )
        params = sum(p.numel() for p in setups[(model, w)][0].parameters())
        rows.append(
            {"model": model, "encoder_channels": list(w), "parameters": params,
             "median_step_s": median, "paper_over_this": paper / median}
        )  # fmt: skip
        print(f"{model:7s} {str(w):15s} {params:8d} params  {median:.3f} s/step  "
              f"paper/this {paper / median:.2f}x")  # fmt: skip
    print(json.dumps({"robots": args.robots, "threads": args.threads, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
