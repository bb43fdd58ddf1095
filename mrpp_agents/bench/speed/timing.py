"""The timers of the env benchmark (no torch), each on one config in this process.

:func:`time_env` (``env.step`` with random or expert actions, and resets; several
configs interleaved: :func:`time_envs`), :func:`time_lidar`
(``lidar_scan`` of a team), :func:`time_expert` (the expert's distance-field build),
:func:`profile_env` (cProfile of env steps); :func:`machine_meta` (versions and machine
for a report) and :func:`pin_to_one_core` / :data:`THREAD_VARIABLES` (single-core
measurement). What each figure means, the targets and the command line:
:mod:`mrpp_agents.bench.speed.env_measure`.
"""

from __future__ import annotations

import os
import platform
import sys
import time
from typing import Any

import numpy as np

from mrpp_env.config import EnvConfig

THREAD_VARIABLES: tuple[str, ...] = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
"""Environment variables a single-core measurement sets to 1 before numba / numpy load."""


def pin_to_one_core() -> int | None:
    """Pin this process to one CPU (the lowest it may use); its id, ``None`` if unsupported."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    cpu = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    return cpu


ACTION_SOURCES: tuple[str, ...] = ("random", "expert")
"""What acts in :func:`time_env`: ``"random"``, every live agent samples its seeded action
space (robots random-walk, pile up and touch a lot); ``"expert"``, every agent takes its
``expert_action`` label (needs ``expert_labels``; the data-generation workload, robots
move as a trained policy would)."""


def time_env(
    config: EnvConfig, steps: int, seed: int, resets: int = 3, actions: str = "random"
) -> dict[str, Any]:
    """Time ``steps`` ``env.step`` calls with ``actions`` (:data:`ACTION_SOURCES`; what is
    timed: :mod:`mrpp_agents.bench.speed.env_measure`); when no episode ends within them, ``resets`` extra
    resets are timed (the first reset is timed too, as ``first_reset_ms``).
    ``fast_path_fraction``: the share of steps the physics took without pymunk
    (:mod:`mrpp_env.physics`, *Fast path*)."""
    return time_envs([config], steps, seed, resets, actions)[0]


def time_envs(
    configs: list[EnvConfig], steps: int, seed: int, resets: int = 3, actions: str = "random"
) -> list[dict[str, Any]]:
    """:func:`time_env` of several configs *interleaved*: one env per config, all with
    ``seed``, stepped in lockstep (step ``t`` of every env, in rotating order, before step
    ``t + 1`` of any), so that a load change on a shared machine hits every config alike
    and their ratio is a side-by-side measurement. One result per config, in order.

    Each env's step then starts with caches the other envs' steps filled, so use it for
    configs of the same size (an option on / off): interleaved with a 240-robot env, a
    15-robot env measured at less than half its speed alone."""
    if actions not in ACTION_SOURCES:
        raise ValueError(f"time_envs: actions must be one of {ACTION_SOURCES}, got {actions!r}")
    if actions == "expert" and not all(c.expert_labels for c in configs):
        raise ValueError("time_envs: actions='expert' needs config.expert_labels=True")
    timers = [_EnvTimer(config, seed, actions) for config in configs]
    for t in range(steps):
        for k in range(len(timers)):
            timers[(t + k) % len(timers)].step()
    return [timer.result(resets) for timer in timers]


class _EnvTimer:
    """One env of :func:`time_envs`: its episodes, step and reset times."""

    def __init__(self, config: EnvConfig, seed: int, actions: str) -> None:
        from mrpp_env.env import parallel_env

        self.config, self.actions = config, actions
        self.env = env = parallel_env(config=config)
        t_first = time.perf_counter()
        _, self.infos = env.reset(seed=seed)
        self.first_reset_ms = (time.perf_counter() - t_first) * 1e3
        for i, agent in enumerate(env.possible_agents):
            env.action_space(agent).seed(seed + i)
        *_, self.infos = env.step(self._act())  # numba warm-up
        self.step_times: list[float] = []
        self.reset_times: list[float] = []
        self.agent_steps = self.episodes = self.fast = self.physics_steps = 0

    def _act(self) -> dict[str, int]:
        env = self.env
        if self.actions == "expert":
            return {a: self.infos[a]["expert_action"] for a in env.agents}
        return {a: env.action_space(a).sample() for a in env.agents}

    def _count_physics(self) -> None:
        self.fast += self.env._physics.fast_steps
        self.physics_steps += self.env._physics.steps

    def step(self) -> None:
        clock = time.perf_counter
        if not self.env.agents:
            self.episodes += 1
            self._count_physics()
            t0 = clock()
            _, self.infos = self.env.reset()
            self.reset_times.append(clock() - t0)
        chosen = self._act()
        self.agent_steps += len(chosen)
        t0 = clock()
        *_, self.infos = self.env.step(chosen)
        self.step_times.append(clock() - t0)

    def result(self, resets: int) -> dict[str, Any]:
        self._count_physics()
        clock = time.perf_counter
        if not self.reset_times:  # a short run: measure a few resets anyway
            for _ in range(resets):
                t0 = clock()
                self.env.reset()
                self.reset_times.append(clock() - t0)
        self.env.close()
        step_times, steps = self.step_times, len(self.step_times)
        total = float(np.sum(step_times))
        return {
            "steps": steps,
            "episodes_finished": self.episodes,
            "step_time_s": total,
            "env_steps_per_s": steps / total,
            "agent_steps_per_s": self.agent_steps / total,
            "ms_per_step": total / steps * 1e3,
            "ms_per_step_median": float(np.median(step_times)) * 1e3,
            "ms_per_step_p99": float(np.percentile(step_times, 99)) * 1e3,
            "ms_per_step_max": float(np.max(step_times)) * 1e3,
            "mean_live_agents": self.agent_steps / steps,
            "actions": self.actions,
            "fast_path_fraction": self.fast / max(self.physics_steps, 1),
            "reset_ms_mean": float(np.mean(self.reset_times)) * 1e3,
            "resets_timed": len(self.reset_times),
            "first_reset_ms": self.first_reset_ms,
            "config": self.config.to_dict(),
        }


def time_lidar(config: EnvConfig, seed: int, calls: int, n_worlds: int = 5) -> dict[str, Any]:
    """Time ``lidar_scan`` of all robots at the starts of ``n_worlds`` generated worlds."""
    from mrpp_env.geometry import obstacle_segments, wall_segments
    from mrpp_env.lidar import lidar_scan
    from mrpp_env.world import generate_world

    rng = np.random.default_rng(seed)
    scenes = []
    for _ in range(n_worlds):
        layout = generate_world(config, rng)
        segments = np.concatenate(
            [obstacle_segments(layout.obstacles), wall_segments(config.arena_size)]
        )
        scenes.append((np.asarray(layout.starts, dtype=np.float64), segments))
    ids = np.arange(config.n_robots)
    args = (config.robot_radius,)
    lidar_scan(ids, scenes[0][0], *args, scenes[0][1], config.lidar_rays, config.lidar_range)
    t0 = time.perf_counter()
    for k in range(calls):
        discs, segs = scenes[k % n_worlds]
        lidar_scan(ids, discs, *args, segs, config.lidar_rays, config.lidar_range)
    elapsed = time.perf_counter() - t0
    return {
        "calls": calls,
        "worlds": n_worlds,
        "robots_per_call": int(len(ids)),
        "calls_per_s": calls / elapsed,
        "ms_per_call": elapsed / calls * 1e3,
    }


def time_expert(config: EnvConfig, seed: int, n_worlds: int) -> dict[str, Any]:
    """Time ``build_distance_field`` on ``n_worlds`` worlds (and ``generate_world``)."""
    from mrpp_env.planner import build_distance_field
    from mrpp_env.world import generate_world

    rng = np.random.default_rng(seed)
    gen_times, layouts = [], []
    for _ in range(n_worlds):
        t0 = time.perf_counter()
        layouts.append(generate_world(config, rng))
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


def machine_meta() -> dict[str, Any]:
    """Versions and machine of this process (for a benchmark's details)."""
    import numba
    import pymunk

    import mrpp_env

    meta = {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "pymunk": pymunk.version,
        "mrpp_env": mrpp_env.__version__,
        "processor": platform.processor() or platform.machine(),
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "timestamp": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "threads": {v: os.environ.get(v) for v in THREAD_VARIABLES},
    }
    try:
        with open("/proc/cpuinfo") as f:
            model = next((ln.split(":", 1)[1].strip() for ln in f if "model name" in ln), None)
        if model:
            meta["processor"] = model
    except OSError:
        pass
    return meta


def profile_env(config: EnvConfig, steps: int, seed: int, top: int = 20) -> None:
    """cProfile ``steps`` random-action env steps (resets included) and print the top
    functions by own time: which part of a step dominates."""
    import cProfile
    import pstats

    from mrpp_env.env import parallel_env

    env = parallel_env(config=config)
    env.reset(seed=seed)
    for i, agent in enumerate(env.possible_agents):
        env.action_space(agent).seed(seed + i)

    def run() -> None:
        for _ in range(steps):
            if not env.agents:
                env.reset()
            env.step({a: env.action_space(a).sample() for a in env.agents})

    profiler = cProfile.Profile()
    profiler.runcall(run)
    print(
        f"\ncProfile: {steps} steps, {config.n_obstacles} obstacles, "
        f"expert_labels={config.expert_labels} (profiling inflates Python-heavy parts)"
    )
    pstats.Stats(profiler, stream=sys.stdout).sort_stats("tottime").print_stats(top)
