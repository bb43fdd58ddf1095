"""Single-core speed of the mrpp env, its lidar and its expert, and of the same scene in VMAS.

Command (the default run takes about a minute on a 2-core machine, half of it VMAS)::

    python benchmarks/env_speed.py [--steps 2000] [--seed 0] [--json OUT.json] [--skip-vmas]

Everything runs in one process pinned to one core: ``NUMBA_NUM_THREADS``,
``OMP_NUM_THREADS`` and ``MKL_NUM_THREADS`` are set to 1 before numba / torch load,
``torch.set_num_threads(1)`` for VMAS, and the process is pinned to one CPU where the OS
allows it. The scene is the paper's: 15 robots (discs of 0.2 m), 360 lidar rays of 5 m,
local maps of d = 40 cells, a 20 m arena with 30 and with 40 rectangular obstacles
(``EnvConfig`` defaults otherwise). Numba kernels are compiled (one reset + step, one
lidar call, one planner build) before anything is timed.

What each number means
----------------------
``env (labels on)`` / ``env (labels off)``
    ``mrpp_env.parallel_env`` with full observations and ``expert_labels`` True / False;
    every live agent samples its own (seeded) action space each step. Only the
    ``env.step`` call is timed: action sampling and the reset that starts a new episode
    when ``env.agents`` is empty (after ``max_cycles`` = 100 steps, or when every robot
    reached its goal) are not. ``env-steps/s`` = steps / total step time;
    ``agent-steps/s`` = (live agents summed over the timed steps) / total step time;
    ``ms/step`` = mean step time (``median`` and ``p99`` of the per-step times beside it,
    to spot outliers from other processes); ``reset ms`` = mean ``env.reset()`` time (world
    generation, expert distance field, physics and first observation).
``lidar (15 robots)``
    ``mrpp_env.lidar.lidar_scan`` of all 15 robots of a generated world (one call =
    15 × 360 rays against the obstacle edges, the walls and the other robots): calls/s
    and ms/call, cycling over a few worlds.
``expert build``
    ``mrpp_env.planner.build_distance_field(config, obstacles, goals)`` (the per-reset
    expert preprocessing) in ms: mean, min and max over several worlds from
    ``mrpp_env.generate_world``; ``world gen`` is the mean ``generate_world`` time
    (which itself builds a field for its reachability check).
``VMAS``
    The same scene in VMAS (``benchmarks/vmas_scene.py``): 15 disc agents at the mrpp
    world's starts, the world's 40 boxes as fixed rotated landmarks plus the 4 walls, a
    360-ray 5 m ``vmas.simulator.sensors.Lidar`` per agent, random continuous actions,
    on CPU. ``num_envs=1`` and ``num_envs=32`` batched; a batched step call counts as
    ``num_envs`` env-steps. Only ``env.step`` is timed; it is reset every 100 steps.
``ratio``
    mrpp env-steps/s (40 obstacles, labels off) / VMAS env-steps/s, for VMAS single-env
    and batched.

The targets of the speed issue are printed beside the measurements: ≥ 1000 env-steps/s
with labels off, ≥ 400 with labels on, ≥ 20× VMAS (single env), expert build ≤ 50 ms
(each checked at 30 and at 40 obstacles).

``--profile STEPS`` also prints a cProfile of that many steps (40 obstacles, labels on),
sorted by own time. ``--json OUT`` writes every number with the seed, the step counts, the full
``EnvConfig`` of each case, the versions and the machine.
"""

from __future__ import annotations

import os

os.environ["NUMBA_NUM_THREADS"] = "1"  # before numba / torch are imported
os.environ["OMP_NUM_THREADS"] = "1"
os.environ["MKL_NUM_THREADS"] = "1"

import argparse
import dataclasses
import json
import math
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import mrpp_env
from mrpp_env.geometry import obstacle_segments, wall_segments
from mrpp_env.lidar import lidar_scan
from mrpp_env.planner import build_distance_field

N_ROBOTS = 15
N_RAYS = 360
LOCAL_MAP = 40
OBSTACLE_COUNTS = (30, 40)
VMAS_OBSTACLES = 40
VMAS_BATCH = 32

TARGET_LABELS_OFF = 1000.0  # env-steps/s
TARGET_LABELS_ON = 400.0  # env-steps/s
TARGET_VMAS_RATIO = 20.0  # × VMAS single env
TARGET_EXPERT_MS = 50.0  # ms per build


def pin_to_one_core() -> int | None:
    """Pin this process to one CPU (the lowest it may use); the CPU id, None if unsupported."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    cpu = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    return cpu


def make_config(n_obstacles: int, expert_labels: bool) -> mrpp_env.EnvConfig:
    return mrpp_env.EnvConfig(
        n_obstacles=n_obstacles,
        expert_labels=expert_labels,
        n_robots=N_ROBOTS,
        lidar_rays=N_RAYS,
        local_map_size=LOCAL_MAP,
    )


def world_segments(layout: mrpp_env.WorldLayout, arena_size: float) -> np.ndarray:
    return np.concatenate([obstacle_segments(layout.obstacles), wall_segments(arena_size)])


# ----------------------------------------------------------------------------- mrpp env


def bench_env(config: mrpp_env.EnvConfig, steps: int, seed: int) -> dict[str, Any]:
    """Time ``steps`` env.step calls with random actions (see the module docstring)."""
    env = mrpp_env.parallel_env(config=config)
    env.reset(seed=seed)
    for i, agent in enumerate(env.possible_agents):
        env.action_space(agent).seed(seed + i)
    env.step({a: env.action_space(a).sample() for a in env.agents})  # numba warm-up

    step_times: list[float] = []
    reset_times: list[float] = []
    agent_steps = 0
    episodes_done = 0
    clock = time.perf_counter
    for _ in range(steps):
        if not env.agents:
            episodes_done += 1
            t0 = clock()
            env.reset()
            reset_times.append(clock() - t0)
        actions = {a: env.action_space(a).sample() for a in env.agents}
        agent_steps += len(actions)
        t0 = clock()
        env.step(actions)
        step_times.append(clock() - t0)
    if not reset_times:  # a short run: measure a few resets anyway
        for _ in range(3):
            t0 = clock()
            env.reset()
            reset_times.append(clock() - t0)
    env.close()
    step_time = float(np.sum(step_times))
    return {
        "steps": steps,
        "episodes_finished": episodes_done,
        "step_time_s": step_time,
        "env_steps_per_s": steps / step_time,
        "agent_steps_per_s": agent_steps / step_time,
        "ms_per_step": step_time / steps * 1e3,
        "ms_per_step_median": float(np.median(step_times)) * 1e3,
        "ms_per_step_p99": float(np.percentile(step_times, 99)) * 1e3,
        "ms_per_step_max": float(np.max(step_times)) * 1e3,
        "mean_live_agents": agent_steps / steps,
        "reset_ms_mean": float(np.mean(reset_times)) * 1e3,
        "resets_timed": len(reset_times),
    }


def bench_lidar(config: mrpp_env.EnvConfig, seed: int, calls: int, n_worlds: int = 5):
    """Time ``lidar_scan`` of all robots at the starts of ``n_worlds`` generated worlds."""
    rng = np.random.default_rng(seed)
    scenes = []
    for _ in range(n_worlds):
        layout = mrpp_env.generate_world(config, rng)
        scenes.append(
            (np.asarray(layout.starts, dtype=np.float64), world_segments(layout, config.arena_size))
        )
    ids = np.arange(config.n_robots)
    r, rng_max = config.robot_radius, config.lidar_range
    discs, segs = scenes[0]
    lidar_scan(ids, discs, r, segs, config.lidar_rays, rng_max)  # warm-up
    t0 = time.perf_counter()
    for k in range(calls):
        discs, segs = scenes[k % n_worlds]
        lidar_scan(ids, discs, r, segs, config.lidar_rays, rng_max)
    elapsed = time.perf_counter() - t0
    return {
        "calls": calls,
        "worlds": n_worlds,
        "robots_per_call": int(len(ids)),
        "calls_per_s": calls / elapsed,
        "ms_per_call": elapsed / calls * 1e3,
    }


def bench_expert(config: mrpp_env.EnvConfig, seed: int, n_worlds: int) -> dict[str, Any]:
    """Time ``build_distance_field`` on ``n_worlds`` worlds (and ``generate_world``)."""
    rng = np.random.default_rng(seed)
    gen_times, layouts = [], []
    for _ in range(n_worlds):
        t0 = time.perf_counter()
        layouts.append(mrpp_env.generate_world(config, rng))
        gen_times.append(time.perf_counter() - t0)
    build_distance_field(config, layouts[0].obstacles, layouts[0].goals)  # warm-up
    times = []
    for layout in layouts:
        t0 = time.perf_counter()
        build_distance_field(config, layout.obstacles, layout.goals)
        times.append(time.perf_counter() - t0)
    ms = np.array(times) * 1e3
    return {
        "worlds": n_worlds,
        "planner": config.planner,
        "build_ms_mean": float(ms.mean()),
        "build_ms_min": float(ms.min()),
        "build_ms_max": float(ms.max()),
        "world_gen_ms_mean": float(np.mean(gen_times) * 1e3),
    }


def profile_env(config: mrpp_env.EnvConfig, steps: int, seed: int, top: int = 20) -> None:
    """cProfile ``steps`` random-action env steps (resets included) and print the top
    functions by own time: which part of a step dominates."""
    import cProfile
    import pstats

    env = mrpp_env.parallel_env(config=config)
    env.reset(seed=seed)
    for i, agent in enumerate(env.possible_agents):
        env.action_space(agent).seed(seed + i)
    env.step({a: env.action_space(a).sample() for a in env.agents})

    def run() -> None:
        for _ in range(steps):
            if not env.agents:
                env.reset()
            env.step({a: env.action_space(a).sample() for a in env.agents})

    profiler = cProfile.Profile()
    profiler.runcall(run)
    print(
        f"\ncProfile: {steps} steps, {config.n_obstacles} obstacles, "
        f"expert_labels={config.expert_labels} (profiling overhead inflates Python-heavy parts)"
    )
    pstats.Stats(profiler, stream=sys.stdout).sort_stats("tottime").print_stats(top)


# --------------------------------------------------------------------------------- VMAS


def bench_vmas(layout: mrpp_env.WorldLayout, num_envs: int, calls: int, seed: int):
    """Time ``calls`` VMAS step calls of the mrpp scene with ``num_envs`` batched envs."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from vmas_scene import make_vmas_env

    env = make_vmas_env(layout.obstacles, layout.starts, num_envs=num_envs, seed=seed)
    env.reset()
    env.step(env.get_random_actions())  # warm-up
    step_time = 0.0
    max_cycles = 100
    for k in range(calls):
        if k and k % max_cycles == 0:
            env.reset()
        actions = env.get_random_actions()
        t0 = time.perf_counter()
        env.step(actions)
        step_time += time.perf_counter() - t0
    env_steps = calls * num_envs
    return {
        "num_envs": num_envs,
        "step_calls": calls,
        "step_time_s": step_time,
        "env_steps_per_s": env_steps / step_time,
        "agent_steps_per_s": env_steps * len(layout.starts) / step_time,
        "ms_per_step_call": step_time / calls * 1e3,
    }


# ------------------------------------------------------------------------------- report


def fmt(value: float, digits: int = 1) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    return f"{value:,.{digits}f}"


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def print_report(results: dict[str, Any]) -> list[dict[str, Any]]:
    """Print the tables; return the target checks."""
    meta = results["meta"]
    print(
        f"\nmrpp_env speed — 1 core (cpu {meta['pinned_cpu']}), seed {meta['seed']}, "
        f"{N_ROBOTS} robots, {N_RAYS} rays, d = {LOCAL_MAP}, {meta['steps']} steps per env case"
    )
    print(
        f"python {meta['python']}, numpy {meta['numpy']}, numba {meta['numba']}, "
        f"pymunk {meta['pymunk']}; {meta['processor']}"
    )
    checks: list[dict[str, Any]] = []

    header = (
        f"{'case':<28}{'env-steps/s':>12}{'agent-steps/s':>15}{'ms/step':>9}{'median':>8}"
        f"{'p99':>7}{'reset ms':>10}  target (env-steps/s)"
    )
    print("\n" + header)
    print("-" * len(header))
    for n_obs in OBSTACLE_COUNTS:
        block = results["mrpp"][str(n_obs)]
        for key, label, target in (
            ("labels_on", "labels on", TARGET_LABELS_ON),
            ("labels_off", "labels off", TARGET_LABELS_OFF),
        ):
            r = block[key]
            ok = r["env_steps_per_s"] >= target
            checks.append(
                {
                    "name": f"env {label}, {n_obs} obstacles",
                    "value": r["env_steps_per_s"],
                    "target": f">= {target:g} env-steps/s",
                    "pass": ok,
                }
            )
            name = f"env, {label}, {n_obs} obst"
            print(
                f"{name:<28}{fmt(r['env_steps_per_s']):>12}"
                f"{fmt(r['agent_steps_per_s'], 0):>15}{fmt(r['ms_per_step'], 3):>9}"
                f"{fmt(r['ms_per_step_median'], 3):>8}{fmt(r['ms_per_step_p99'], 2):>7}"
                f"{fmt(r['reset_ms_mean'], 1):>10}  >= {target:g}: {verdict(ok)}"
            )

    print(f"\n{'lidar_scan, 15 robots':<30}{'calls/s':>13}{'ms/call':>15}")
    print("-" * 58)
    for n_obs in OBSTACLE_COUNTS:
        r = results["mrpp"][str(n_obs)]["lidar"]
        name = f"{n_obs} obstacles"
        print(f"{name:<30}{fmt(r['calls_per_s']):>13}{fmt(r['ms_per_call'], 3):>15}")

    print(
        f"\n{'expert build (per reset)':<30}{'mean ms':>10}{'min':>8}{'max':>8}"
        f"{'world gen ms':>14}  target"
    )
    print("-" * 96)
    for n_obs in OBSTACLE_COUNTS:
        r = results["mrpp"][str(n_obs)]["expert_build"]
        ok = r["build_ms_mean"] <= TARGET_EXPERT_MS
        checks.append(
            {
                "name": f"expert build, {n_obs} obstacles",
                "value": r["build_ms_mean"],
                "target": f"<= {TARGET_EXPERT_MS:g} ms",
                "pass": ok,
            }
        )
        name = f"{n_obs} obst, {r['planner']}, {r['worlds']} worlds"
        print(
            f"{name:<30}"
            f"{fmt(r['build_ms_mean'], 2):>10}{fmt(r['build_ms_min'], 2):>8}"
            f"{fmt(r['build_ms_max'], 2):>8}{fmt(r['world_gen_ms_mean'], 1):>14}"
            f"  <= {TARGET_EXPERT_MS:g} ms: {verdict(ok)}"
        )

    vmas = results.get("vmas")
    if vmas is None:
        print(f"\nVMAS: skipped ({results['meta']['vmas_skipped']})")
        return checks
    print(
        f"\nVMAS {vmas['version']}, torch {vmas['torch']} (CPU, 1 thread), same world as "
        f"mrpp {VMAS_OBSTACLES} obstacles"
    )
    print(f"{'case':<30}{'env-steps/s':>13}{'agent-steps/s':>15}{'ms/call':>10}{'calls':>7}")
    print("-" * 75)
    for key in ("single", "batched"):
        r = vmas[key]
        name = f"VMAS num_envs={r['num_envs']}"
        print(
            f"{name:<30}{fmt(r['env_steps_per_s']):>13}"
            f"{fmt(r['agent_steps_per_s'], 0):>15}{fmt(r['ms_per_step_call'], 1):>10}"
            f"{r['step_calls']:>7}"
        )
    ratio = vmas["ratio_single"]
    ok = ratio >= TARGET_VMAS_RATIO
    checks.append(
        {
            "name": "mrpp / VMAS single env (40 obstacles, labels off)",
            "value": ratio,
            "target": f">= {TARGET_VMAS_RATIO:g}x",
            "pass": ok,
        }
    )
    print(
        f"ratio mrpp (labels off, {VMAS_OBSTACLES} obst) / VMAS single env: {ratio:,.1f}x   "
        f"target >= {TARGET_VMAS_RATIO:g}x: {verdict(ok)}"
    )
    print(
        f"ratio mrpp (labels off, {VMAS_OBSTACLES} obst) / VMAS num_envs={VMAS_BATCH} "
        f"(per env-step): {vmas['ratio_batched']:,.1f}x"
    )
    return checks


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="Single-core speed of mrpp_env (and of the same scene in VMAS)."
    )
    parser.add_argument("--steps", type=int, default=2000, help="env steps per mrpp case")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None, help="write all numbers here")
    parser.add_argument("--skip-vmas", action="store_true", help="do not run the VMAS half")
    parser.add_argument("--lidar-calls", type=int, default=2000)
    parser.add_argument("--expert-worlds", type=int, default=10)
    parser.add_argument("--vmas-steps", type=int, default=200, help="VMAS single-env steps")
    parser.add_argument(
        "--vmas-batched-steps",
        type=int,
        default=20,
        help=f"VMAS step calls with num_envs={VMAS_BATCH} (each counts {VMAS_BATCH} env-steps)",
    )
    parser.add_argument(
        "--profile",
        type=int,
        default=0,
        metavar="STEPS",
        help="also cProfile this many steps (40 obstacles, labels on) and print the top functions",
    )
    args = parser.parse_args(argv)
    if args.steps < 1:
        parser.error(f"--steps must be >= 1, got {args.steps}")

    import numba
    import pymunk

    pinned = pin_to_one_core()
    results: dict[str, Any] = {
        "meta": {
            "seed": args.seed,
            "steps": args.steps,
            "lidar_calls": args.lidar_calls,
            "expert_worlds": args.expert_worlds,
            "pinned_cpu": pinned,
            "threads": {
                v: os.environ[v]
                for v in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
            },
            "python": platform.python_version(),
            "numpy": np.__version__,
            "numba": numba.__version__,
            "pymunk": pymunk.version,
            "mrpp_env": mrpp_env.__version__,
            "processor": platform.processor() or platform.machine(),
            "platform": platform.platform(),
            "timestamp": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        },
        "targets": {
            "labels_off_env_steps_per_s": TARGET_LABELS_OFF,
            "labels_on_env_steps_per_s": TARGET_LABELS_ON,
            "vmas_ratio": TARGET_VMAS_RATIO,
            "expert_build_ms": TARGET_EXPERT_MS,
        },
        "mrpp": {},
    }
    try:
        with open("/proc/cpuinfo") as f:
            model = next((ln.split(":", 1)[1].strip() for ln in f if "model name" in ln), None)
        if model:
            results["meta"]["processor"] = model
    except OSError:
        pass

    t_start = time.perf_counter()
    for n_obs in OBSTACLE_COUNTS:
        block: dict[str, Any] = {}
        for key, labels in (("labels_on", True), ("labels_off", False)):
            cfg = make_config(n_obs, labels)
            print(
                f"[{time.perf_counter() - t_start:6.1f}s] env {n_obs} obstacles, "
                f"expert_labels={labels} ...",
                flush=True,
            )
            block[key] = bench_env(cfg, args.steps, args.seed)
            block[key]["config"] = dataclasses.asdict(cfg)
        cfg = make_config(n_obs, False)
        print(
            f"[{time.perf_counter() - t_start:6.1f}s] lidar + expert, {n_obs} obstacles ...",
            flush=True,
        )
        block["lidar"] = bench_lidar(cfg, args.seed, args.lidar_calls)
        block["expert_build"] = bench_expert(cfg, args.seed, args.expert_worlds)
        results["mrpp"][str(n_obs)] = block

    if args.skip_vmas:
        results["meta"]["vmas_skipped"] = "--skip-vmas"
    else:
        try:
            import torch
            import vmas
        except ImportError as exc:
            results["meta"]["vmas_skipped"] = f"not importable: {exc}"
        else:
            torch.set_num_threads(1)
            cfg = make_config(VMAS_OBSTACLES, False)
            layout = mrpp_env.generate_world(cfg, np.random.default_rng(args.seed))
            vm: dict[str, Any] = {
                "version": vmas.__version__,
                "torch": torch.__version__,
                "obstacles": layout.obstacles.tolist(),
                "starts": layout.starts.tolist(),
            }
            for key, num_envs, calls in (
                ("single", 1, args.vmas_steps),
                ("batched", VMAS_BATCH, args.vmas_batched_steps),
            ):
                print(
                    f"[{time.perf_counter() - t_start:6.1f}s] VMAS num_envs={num_envs}, "
                    f"{calls} step calls ...",
                    flush=True,
                )
                vm[key] = bench_vmas(layout, num_envs, calls, args.seed)
            mrpp_rate = results["mrpp"][str(VMAS_OBSTACLES)]["labels_off"]["env_steps_per_s"]
            vm["ratio_single"] = mrpp_rate / vm["single"]["env_steps_per_s"]
            vm["ratio_batched"] = mrpp_rate / vm["batched"]["env_steps_per_s"]
            results["vmas"] = vm
    results["meta"]["total_s"] = time.perf_counter() - t_start

    results["checks"] = print_report(results)
    print(f"\ntotal {results['meta']['total_s']:.0f} s")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2))
        print(f"wrote {args.json}")
    if args.profile > 0:
        profile_env(make_config(VMAS_OBSTACLES, True), args.profile, args.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
