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
* ONNX decision latency per robot — the network's per-robot stages exported by
  :mod:`mrpp_agents.export` and run by onnxruntime on one thread
  (:func:`mrpp_agents.export.time_robot_decision`: encode, ``hops`` × (send, receive
  from 4 neighbours), decide), median of 50; target ≤ :data:`TARGET_ONNX_MS` ms. Only
  with the ``onnx`` extra installed (``details["onnx"]`` says why not otherwise);
* parameters and the bytes a robot sends per step (hops × F × 4 for float32);
* achieved GFLOP/s of each training step: its floating-point operations counted by
  ``torch.utils.flop_counter`` (forward + backward; convolutions and matrix products)
  divided by the step's time, beside the cores' fp32 peak
  (:func:`fp32_peak_gflops`: nominal from the clock and the vector units, and a
  2048 × 2048 MKL ``sgemm`` measured in the same run, the practical ceiling on a
  shared machine);
* CNN training set-ups side by side (``cnn_setups``): the default float32 step (what
  ``mrpp train`` ran before the speed settings), one thread, channels-last, bfloat16
  autocast (:class:`mrpp_agents.bc.config.TrainConfig`), each timed in turns in the same
  run so a shared machine's load hits all of them alike, and where the default step's
  time goes (``cnn_profile``: shares of the profiler's self CPU time by operation
  kind, and the batch assembly time of a 16-snapshot batch).

CPU runs use all cores torch sees (``torch_threads`` in the details) unless a set-up
says otherwise; ``load_average`` records how busy the machine was. ``OMP_WAIT_POLICY``
is set to ``PASSIVE`` as ``mrpp`` does (:data:`mrpp_agents.cli.OMP_WAIT_POLICY`) unless
it is set. One target (the ONNX latency); :data:`PEAK_FRACTION_GOAL` is the issue's goal
for the CNN, shown beside the figure.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mrpp_agents.bench.speed.report import Figure, SpeedReport, Target, dumps_details
from mrpp_env._util.validation import check_int

SNAPSHOTS = 40
"""Team snapshots generated for the measurement (one batch of 16 is used)."""

TARGET_ONNX_MS = 2.0
"""Decision latency per robot of the exported stages on one core (ms)."""

PEAK_FRACTION_GOAL = 0.5
"""The issue's goal for the CNN training step: half the cores' nominal fp32 peak."""

CNN_SETUPS: dict[str, dict[str, Any]] = {
    "float32": {},
    "float32, 1 thread": {"threads": 1},
    "channels-last": {"channels_last": True},
    "channels-last, 1 thread": {"channels_last": True, "threads": 1},
    "bf16 autocast, channels-last": {"channels_last": True, "amp": True},
    "bf16 autocast, channels-last, 1 thread": {"channels_last": True, "amp": True, "threads": 1},
}
"""CNN training set-ups (:class:`mrpp_agents.bc.config.TrainConfig` fields) timed side by
side; the first is the default and the reference of the speed-ups."""

PROFILE_KINDS: dict[str, tuple[str, ...]] = {
    "convolution": ("convolution",),
    "batchnorm": ("batch_norm",),
    "relu": ("relu", "clamp_min", "threshold_backward"),
    "max-pool": ("max_pool",),
    "linear": ("aten::mm", "aten::addmm", "aten::bmm"),
    "optimizer": ("_foreach", "aten::sqrt", "aten::lerp", "aten::addcmul", "aten::addcdiv",
                  "aten::div", "aten::mul", "aten::add"),
}  # fmt: skip
"""Operation kinds of ``cnn_profile`` (substrings of aten operator names; the rest is
"other")."""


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
    gflop = _step_gflop(train_step)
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
    onnx = _onnx_latency(net) if device.type == "cpu" else None
    return {
        "model": name,
        "hops": net.hops,
        "onnx_ms_per_robot": onnx,
        "parameters": net.num_parameters(),
        "message_bytes_per_step": net.message_bytes_per_step(),
        "train_snapshots_per_s": batch.num_teams / step_s,
        "train_step_ms": step_s * 1e3,
        "train_gflop_per_step": gflop,
        "train_gflops": gflop / step_s,
        "team_inference_ms": team_s * 1e3,
        "decentralised_ms_per_robot": dec_s * 1e3 / team.num_nodes,
    }


def _onnx_latency(net: Any) -> float | None:
    """ms of one robot's decision with the exported stages (None without the extra)."""
    try:
        from mrpp_agents.export import RobotRuntime, export_network, time_robot_decision

        with tempfile.TemporaryDirectory() as folder:
            export_network(net.cpu().eval(), folder)
            return time_robot_decision(RobotRuntime(folder, threads=1)) * 1e3
    except ImportError:
        return None


def _step_gflop(step: Callable[[], Any]) -> float:
    """Floating-point operations of one call of ``step`` (forward + backward), in GFLOP
    (``torch.utils.flop_counter``: convolutions, matrix products; elementwise work not
    counted)."""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        step()
    return counter.get_total_flops() / 1e9


def _cpu_info() -> dict[str, Any]:
    """Model name, clock (MHz) and vector flags of this CPU (Linux ``/proc/cpuinfo``;
    empty where it cannot be read)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return {}
    info: dict[str, Any] = {}
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key, value = key.strip(), value.strip()
        if key == "model name":
            info.setdefault("model", value)
        elif key == "cpu MHz":
            info.setdefault("mhz", float(value))
        elif key == "flags":
            info.setdefault("flags", value.split())
    return info


def fp32_peak_gflops(threads: int, repeats: int = 3) -> dict[str, Any]:
    """The fp32 peak of ``threads`` cores.

    ``nominal``: cores × clock × FLOP per cycle, 64 with AVX-512 (two 16-lane FMA units,
    an assumption: some parts have one), 32 with AVX2 + FMA, 8 otherwise; the clock is
    ``/proc/cpuinfo``'s "cpu MHz" (the base clock a VM reports; turbo can be higher).
    ``sgemm``: a 2048 × 2048 float32 matrix product through torch (MKL), median of
    ``repeats`` after a warm-up, measured now so it shares the machine's load with the
    figures beside it.
    """
    import torch

    info = _cpu_info()
    flags = set(info.get("flags", ()))
    per_cycle = 64 if "avx512f" in flags else 32 if {"avx2", "fma"} <= flags else 8
    nominal = threads * info["mhz"] / 1e3 * per_cycle if "mhz" in info else float("nan")
    a = torch.randn(2048, 2048)
    a @ a
    seconds = _median_seconds(lambda: a @ a, repeats, torch.device("cpu"))
    return {
        "cpu": info.get("model", "unknown"),
        "mhz": info.get("mhz"),
        "threads": threads,
        "flop_per_cycle": per_cycle,
        "nominal": nominal,
        "sgemm": 2 * 2048**3 / seconds / 1e9,
    }


def _onnx_status() -> str:
    """onnxruntime's version, or why the ONNX latency was not measured."""
    try:
        import onnx  # noqa: F401
        import onnxruntime
    except ImportError:
        return "not measured: pip install 'mrpp-geognn[onnx]'"
    return f"onnxruntime {onnxruntime.__version__}"


def time_cnn_setups(batch: Any, steps: int, setups: dict[str, dict[str, Any]]) -> list[dict]:
    """Training snapshots/s of the CNN under each of ``setups`` (CPU), timed in turns:
    one warm-up step each, then ``steps`` rounds of one step of every set-up; medians."""
    import torch
    import torch.nn.functional as F

    from mrpp_agents.bc.config import TrainConfig
    from mrpp_agents.bc.steps import StepRuntime
    from mrpp_agents.nn import PolicyNet

    device = torch.device("cpu")
    default_threads = torch.get_num_threads()
    runs = {}
    for name, fields in setups.items():
        cfg = TrainConfig(**fields)
        torch.manual_seed(0)
        net = PolicyNet("cnn").to(device).train()
        runtime = StepRuntime(net, cfg, device)
        optimizer = torch.optim.Adam(
            net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, foreach=True
        )
        moved = runtime.batch(batch)

        def step(runtime=runtime, optimizer=optimizer, moved=moved) -> None:
            loss = F.cross_entropy(runtime.logits(moved), moved.labels)
            runtime.step(optimizer, loss)

        runs[name] = (step, cfg.threads or default_threads)
    times: dict[str, list[float]] = {name: [] for name in runs}
    try:
        for round_ in range(steps + 1):
            for name, (step, threads) in runs.items():
                torch.set_num_threads(threads)
                start = time.perf_counter()
                step()
                if round_:  # the first round warms up
                    times[name].append(time.perf_counter() - start)
    finally:
        torch.set_num_threads(default_threads)
    reference = statistics.median(times[next(iter(times))])
    rows = []
    for name, fields in setups.items():
        seconds = statistics.median(times[name])
        rows.append(
            {
                "setup": name,
                "settings": fields,
                "threads": runs[name][1],
                "train_step_ms": seconds * 1e3,
                "train_snapshots_per_s": batch.num_teams / seconds,
                "speedup": reference / seconds,
            }
        )
    return rows


def profile_cnn_step(batch: Any, loader: Any) -> dict[str, Any]:
    """Where the default float32 CNN step's time goes: shares of the profiler's self CPU
    time over 2 steps by :data:`PROFILE_KINDS`, and the batch assembly time (ms per
    16-snapshot batch of ``loader``, its shards already decoded)."""
    import torch
    import torch.nn.functional as F
    from torch.profiler import ProfilerActivity, profile

    from mrpp_agents.nn import PolicyNet

    torch.manual_seed(0)
    net = PolicyNet("cnn").train()
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3, weight_decay=1e-4, foreach=True)

    def step() -> None:
        loss = F.cross_entropy(
            net(batch.local_map, batch.edge_index, batch.edge_attr), batch.labels
        )
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    step()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        step()
        step()
    shares = dict.fromkeys([*PROFILE_KINDS, "other"], 0.0)
    for event in prof.key_averages():
        if not event.key.startswith("aten::") and not event.key.startswith("mkldnn"):
            continue  # wrappers (autograd nodes, Optimizer.step) own no compute
        kind = next(
            (k for k, names in PROFILE_KINDS.items() if any(n in event.key for n in names)),
            "other",
        )
        shares[kind] += event.self_cpu_time_total
    total = sum(shares.values()) or 1.0
    list(loader)  # decode the shards once
    start = time.perf_counter()
    batches = sum(1 for _ in loader)
    assembly_ms = (time.perf_counter() - start) * 1e3 / max(batches, 1)
    return {
        "self_cpu_shares": {k: v / total for k, v in shares.items()},
        "batch_assembly_ms": assembly_ms,
    }


def measure(settings: PolicySpeedSettings = PolicySpeedSettings()) -> dict[str, Any]:
    """Run the benchmark; returns its details (``rows``: one per network)."""
    import torch

    from mrpp_agents.data.batching import collate_teams
    from mrpp_agents.data.loading import make_loader
    from mrpp_agents.nn import NETWORKS
    from mrpp_env.datasets import generate_dataset

    device = torch.device(settings.device)
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as root:
        generate_dataset("complex-grid", SNAPSHOTS, root, seed=settings.seed, progress=False)
        loader = make_loader(root, "train", batch_size=16, shuffle=False)
        batch = next(iter(loader))
        team = collate_teams([loader.dataset[0]])
        cpu = device.type == "cpu"
        profile = profile_cnn_step(batch, loader) if cpu else None
    peak = fp32_peak_gflops(torch.get_num_threads()) if cpu else None
    setups = time_cnn_setups(batch, settings.steps, CNN_SETUPS) if cpu else []
    for row in setups:
        print(f"cnn, {row['setup']}: {row['train_snapshots_per_s']:.1f} snapshots/s", flush=True)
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
        "fp32_peak_gflops": peak,
        "cnn_setups": setups,
        "cnn_profile": profile,
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
        "onnx": _onnx_status(),
        "load_average": [load_before[0], os.getloadavg()[0]],
    }


def figures(details: dict[str, Any]) -> tuple[Figure, ...]:
    """Headline figures of ``details``: per network, parameters, message bytes, training
    throughput, team and decentralised latency (no targets)."""
    out = []
    peak = details.get("fp32_peak_gflops")
    for r in details["rows"]:
        subject = r["model"] if r["model"] == "cnn" else f"{r['model']}, {r['hops']} hops"
        out += [
            Figure(subject, "parameters", float(r["parameters"])),
            Figure(subject, "message bytes/step", float(r["message_bytes_per_step"])),
            Figure(subject, "training snapshots/s", r["train_snapshots_per_s"]),
        ]
        if "train_gflops" in r:
            out.append(Figure(subject, "training GFLOP/s", r["train_gflops"]))
            if peak:
                out.append(
                    Figure(
                        subject,
                        "training share of nominal peak",
                        r["train_gflops"] / peak["nominal"],
                    )
                )
        out += [
            Figure(subject, "team inference ms", r["team_inference_ms"]),
            Figure(subject, "decentralised ms/robot", r["decentralised_ms_per_robot"]),
        ]
        if r.get("onnx_ms_per_robot") is not None:
            target = Target("<=", TARGET_ONNX_MS)
            out.append(Figure(subject, "onnx decision ms/robot", r["onnx_ms_per_robot"], target))
    if peak:
        out += [
            Figure(f"fp32 peak, {peak['threads']} cores", "nominal GFLOP/s", peak["nominal"]),
            Figure(f"fp32 peak, {peak['threads']} cores", "sgemm GFLOP/s", peak["sgemm"]),
        ]
    for r in details.get("cnn_setups") or ():
        out += [
            Figure(f"cnn training, {r['setup']}", "snapshots/s", r["train_snapshots_per_s"]),
            Figure(f"cnn training, {r['setup']}", "speed-up", r["speedup"]),
        ]
    return tuple(out)


def report(details: dict[str, Any]) -> SpeedReport:
    note = f"device {details['device']}"
    if "torch_threads" in details:
        note += f", {details['torch_threads']} torch threads"
    notes = [note]
    if details.get("onnx"):
        notes.append(f"onnx decision latency (1 thread): {details['onnx']}")
    if details.get("load_average"):
        start, end = details["load_average"]
        notes.append(f"load average {start:.2f} at the start, {end:.2f} at the end")
    if details.get("fp32_peak_gflops"):
        p = details["fp32_peak_gflops"]
        notes.append(
            f"peak: {p['cpu']}, {p['mhz']} MHz x {p['flop_per_cycle']} FLOP/cycle x "
            f"{p['threads']} cores; goal: {PEAK_FRACTION_GOAL:.0%} of nominal for the cnn"
        )
    if details.get("cnn_profile"):
        shares = details["cnn_profile"]["self_cpu_shares"]
        split = ", ".join(f"{k} {v:.0%}" for k, v in shares.items())
        assembly = details["cnn_profile"]["batch_assembly_ms"]
        notes.append(f"cnn float32 step, self CPU time: {split}; batch assembly {assembly:.1f} ms")
    return SpeedReport("policy", figures(details), dumps_details(details), tuple(notes))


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
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as mrpp does; before torch loads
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
