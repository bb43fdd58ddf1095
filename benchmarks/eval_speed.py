"""Closed-loop evaluation speed, idle and with every core busy, and where a team step goes.

Command::

    python benchmarks/eval_speed.py [--policy geognn-pretrained] [--maps 2] [--threads 1,2]
                                    [--busy 2] [--json out.json]

For each machine load — ``idle`` (whatever else runs on the machine) and ``busy`` (this
script starts ``--busy`` busy-loop processes, by default one per core, and stops them
afterwards) — and for each torch thread count of ``--threads``, it runs ``--maps``
complex 15-robot maps of the evaluation with seed 0, inside the safety layer, in this
process, exactly as :func:`mrpp_agents.evaluation.closed_loop.evaluate` does with ``workers=1``, and
times every part of a team step:

=============  ==================================================================
``obs``        the env's observation builder (lidar, local maps, line of sight)
``env``        the rest of ``env.step`` (physics, bookkeeping, distances)
``graph``      the communication graph from the observations, argmax, checks
``forward``    the wrapped policy's ``scores`` (for a network: the torch forward)
``safety``     the safety layer's own work (its scores minus the wrapped policy's)
=============  ==================================================================

A case stops at ``--max-seconds`` (default 90 s; at least 20 steps): its ms per step
covers the steps it ran, and its maps per minute is estimated from the steps per map of
a complete case (the worlds and, up to float rounding, the actions are the same).

Then, per load, one plain ``evaluate(policy, maps=--maps)`` call with the library's
defaults gives the end-to-end figure (it includes loading the policy and the bootstrap
intervals, a fixed cost of about a second that matters with few maps). ``threads=2`` is what the closed loop used before
``evaluate`` pinned torch to one thread per process (torch's default is one thread per
core). Figures are maps per minute and milliseconds per team step (wall time); the
machine is shared, so the load average at the start of each case is printed too. Nothing
here fails on a slow machine: the figures are measurements.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import time
from collections import defaultdict
from collections.abc import Iterator
from typing import Any

import torch

import mrpp_env
from mrpp_agents.evaluation.closed_loop import evaluate
from mrpp_agents.evaluation.worlds import build_policy, evaluation_layouts
from mrpp_agents.policies.protocol import Policy
from mrpp_agents.policies.safety import SafeSequentialPolicy
from mrpp_agents.runs.runtime import torch_threads
from mrpp_env import observation as observation_module

PARTS = ("obs", "env", "graph", "forward", "safety")


class _Timed(Policy):
    """Proxy that adds the wall time of ``policy.scores`` to ``clock[key]``."""

    def __init__(self, policy: Policy, clock: dict[str, float], key: str) -> None:
        self.policy, self.clock, self.key = policy, clock, key

    def reset(self) -> None:
        self.policy.reset()

    def scores(self, observations, graph, infos):
        start = time.perf_counter()
        try:
            return self.policy.scores(observations, graph, infos)
        finally:
            self.clock[self.key] += time.perf_counter() - start


@contextlib.contextmanager
def _timed_observations(clock: dict[str, float]) -> Iterator[None]:
    build = observation_module.ObservationBuilder.build

    def timed(self, *args, **kwargs):
        start = time.perf_counter()
        try:
            return build(self, *args, **kwargs)
        finally:
            clock["obs_all"] += time.perf_counter() - start

    observation_module.ObservationBuilder.build = timed
    try:
        yield
    finally:
        observation_module.ObservationBuilder.build = build


class _Stop(Exception):
    """The case ran past its time budget."""


def instrumented_run(
    spec: str, maps: int, threads: int, max_seconds: float = float("inf")
) -> dict[str, Any]:
    """``maps`` evaluation maps in this process, with the per-step split (ms per step).

    A case that runs past ``max_seconds`` stops after the step that crossed it (at
    least 20 steps); its figures cover the steps it ran (``"stopped": True``).
    """
    config = mrpp_env.EnvConfig(map_type="complex", expert_labels=False)
    policy = build_policy(spec, config, safety=True)
    clock: dict[str, float] = defaultdict(float)
    if isinstance(policy, SafeSequentialPolicy):
        policy.policy = _Timed(policy.policy, clock, "forward")
        runner: Policy = _Timed(policy, clock, "safety_all")
    else:
        runner = _Timed(policy, clock, "forward")
    env = mrpp_env.parallel_env(config)
    step = env.step
    done = [0]  # steps of this case
    deadline = time.perf_counter() + max_seconds

    def timed_step(actions):
        start = time.perf_counter()
        try:
            return step(actions)
        finally:
            clock["step_all"] += time.perf_counter() - start
            done[0] += 1
            if done[0] >= 20 and time.perf_counter() > deadline:
                raise _Stop

    def timed_policy(observations, infos):
        start = time.perf_counter()
        try:
            return runner(observations, infos)
        finally:
            clock["policy_all"] += time.perf_counter() - start

    env.step = timed_step  # type: ignore[method-assign]
    full_maps, stopped = 0, False
    layouts = evaluation_layouts(config, maps, seed=0)
    with torch_threads(threads), _timed_observations(clock):
        start = time.perf_counter()
        try:
            for layout in layouts:
                runner.reset()
                mrpp_env.run_episode(env, timed_policy, options={"layout": layout})
                full_maps += 1
        except _Stop:
            stopped = True
        wall = time.perf_counter() - start
    steps, policy_s = done[0], clock["policy_all"]
    safety_all = clock["safety_all"] or clock["forward"]
    split = {
        "obs": clock["obs_all"],  # reset's observation too: counted once per map
        "env": clock["step_all"] - clock["obs_all"],
        "graph": policy_s - safety_all,
        "forward": clock["forward"],
        "safety": safety_all - clock["forward"],
    }
    return {
        "maps": full_maps,
        "steps": steps,
        "stopped": stopped,
        "wall_s": wall,
        "maps_per_min": 60 * full_maps / wall if not stopped else float("nan"),
        "ms_per_step": 1e3 * wall / steps,
        "split_ms_per_step": {k: 1e3 * v / steps for k, v in split.items()},
    }


def library_run(spec: str, maps: int) -> dict[str, Any]:
    """``evaluate(spec, maps=maps)`` with every other argument at its default."""
    start = time.perf_counter()
    result = evaluate(spec, maps=maps, progress=False)
    wall = time.perf_counter() - start
    steps = sum(r.steps for r in result.records)
    return {
        "maps": maps,
        "steps": steps,
        "wall_s": wall,
        "maps_per_min": 60 * maps / wall,
        "ms_per_step": 1e3 * wall / steps,
        "threads": result.threads,
    }


@contextlib.contextmanager
def busy_cores(count: int) -> Iterator[list[int]]:
    """``count`` busy-loop processes for the duration of the block (stopped afterwards)."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]
    try:
        time.sleep(1.0)  # let them reach full speed
        yield [p.pid for p in procs]
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(timeout=10)


def _load() -> float:
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="geognn-pretrained", help="what to evaluate")
    parser.add_argument("--maps", type=int, default=2, help="maps per case")
    parser.add_argument("--threads", default="1,2", help="torch thread counts to compare")
    parser.add_argument("--busy", type=int, default=os.cpu_count() or 2, help="busy processes")
    parser.add_argument(
        "--max-seconds", type=float, default=90.0, help="time budget of one case (seconds)"
    )
    parser.add_argument("--json", default=None, help="also write the figures here")
    args = parser.parse_args()
    thread_counts = [int(t) for t in args.threads.split(",") if t]
    print(
        f"policy {args.policy}, {args.maps} complex maps x 15 robots, safety on; "
        f"{os.cpu_count()} cores, torch {torch.__version__} (default threads "
        f"{torch.get_num_threads()})"
    )
    figures: dict[str, Any] = {"policy": args.policy, "cores": os.cpu_count(), "cases": []}
    instrumented_run(args.policy, 1, 1, max_seconds=0)  # warm-up: imports, numba compilation
    steps_per_map: float | None = None  # the same worlds and actions in every case
    for load in ("idle", "busy"):
        with busy_cores(args.busy if load == "busy" else 0):
            for threads in thread_counts:
                row = {"load": load, "threads": threads, "loadavg": _load()}
                row.update(instrumented_run(args.policy, args.maps, threads, args.max_seconds))
                if not row["stopped"]:
                    steps_per_map = steps_per_map or row["steps"] / row["maps"]
                elif steps_per_map:  # estimated from the steps a complete case needed
                    row["maps_per_min"] = 60e3 / (row["ms_per_step"] * steps_per_map)
                    row["estimated"] = True
                figures["cases"].append(row)
                _print_row(row)
            row = {"load": load, "threads": "evaluate()", "loadavg": _load()}
            row.update(library_run(args.policy, args.maps))
            figures["cases"].append(row)
            _print_row(row)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(figures, f, indent=1)
        print(f"wrote {args.json}")


_HEADER = False


def _print_row(row: dict[str, Any]) -> None:
    global _HEADER
    if not _HEADER:
        parts = " ".join(f"{p:>8}" for p in PARTS)
        print(f"{'load':<5} {'threads':>10} {'loadavg':>7} {'maps/min':>8} {'ms/step':>8} {parts}")
        _HEADER = True
    split = row.get("split_ms_per_step", {})
    parts = " ".join(f"{split[p]:>8.1f}" if p in split else f"{'':>8}" for p in PARTS)
    mark = f" (stopped at the time budget after {row['steps']} steps; maps/min estimated)"
    print(
        f"{row['load']:<5} {row['threads']!s:>10} {row['loadavg']:>7.1f} "
        f"{row['maps_per_min']:>8.2f} {row['ms_per_step']:>8.1f} {parts}"
        + (mark if row.get("stopped") else ""),
        flush=True,
    )


if __name__ == "__main__":
    main()
