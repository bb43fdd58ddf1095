"""The env's own speed benchmark (no torch): single-core speed of
:func:`mrpp_env.parallel_env`, its lidar and its expert on the paper's scene
(:func:`measure_env` → details, :func:`env_figures` → headline figures).

What the env figures mean
-------------------------
``env, labels on|off, N obstacles``
    ``parallel_env`` with full observations and ``expert_labels`` True / False; every
    live agent samples its own (seeded) action space each step. Only ``env.step`` is
    timed: action sampling and the reset that starts a new episode (after
    ``max_cycles`` = 100 steps, or when every robot reached its goal) are not.
    ``env-steps/s`` = steps / total step time; ``agent-steps/s`` = live agents summed
    over the timed steps / total step time. ``details`` also hold the mean, median, p99
    and max step time (to spot outliers from other processes) and ``reset ms`` (world
    generation, expert distance field, physics and first observation).
``env, labels on, expert acting, N obstacles``
    The same with every agent taking its ``expert_action`` (the data-generation
    workload; robots move as a trained policy would, so they rarely touch), with the
    physics fast path (default) and with ``physics_fast_path=False``, the two envs
    stepped in lockstep (:func:`time_envs`): env-steps/s, the share of steps that skipped
    pymunk, and the ratio of the two. Random walkers touch walls and each other in most steps, so the random
    cases above rarely take the fast path (their ``fast_path_fraction`` is in
    ``details``).
``env, labels off, N obstacles: obstacle memory off ÷ on``
    ``parallel_env`` with labels off, without and with the obstacle memory
    (``memory_scale`` = :data:`MEMORY_SCALE`, :mod:`mrpp_env.obstacle_memory`: the
    remembered hits and their channel each step), stepped in lockstep
    (:func:`time_envs`): the cost of the memory as a ratio of env-steps/s.
``lidar, N obstacles``
    :func:`mrpp_env.lidar.lidar_scan` of all robots of a generated world (one call =
    robots × rays against the obstacle edges, the walls and the other robots), cycling
    over 5 worlds: ms per call.
``expert build, N obstacles``
    :func:`mrpp_env.planner.build_distance_field` (the per-reset expert preprocessing),
    mean ms over ``expert_worlds`` worlds from :func:`mrpp_env.generate_world`.
``scaling, N robots, W m, M obstacles`` (``--scaling``; ``benchmarks/env_speed.py`` runs it)
    ``parallel_env`` with labels off at the sizes of :data:`SCALES` (robots, arena side,
    obstacles: density held), ``scale_steps`` steps each: agent-steps/s, its ratio to
    the first size's (target: the largest size within :data:`TARGET_SCALING_RATIO` ×
    of the first, i.e. cost that grows no worse than linearly), and the mean reset time
    (world generation, reachability, expert build, physics, first observation; target
    ≤ :data:`TARGET_RESET_MS` ms at the largest size).
``VMAS …`` / ``mrpp ÷ VMAS``
    Only when the caller adds a ``"vmas"`` block to the details (the VMAS scene needs
    torch, so it lives in ``mrpp_agents.bench.speed.vmas``; ``benchmarks/env_speed.py``
    runs both). The ratio is mrpp env-steps/s (most obstacles, labels off) over VMAS
    single-env env-steps/s.

Targets (of the speed issues): ≥ 3000 env-steps/s with labels off, ≥ 1500 with labels
on (the second round; the first asked 1000 / 400, :data:`LEGACY_TARGETS`, which still
judge a report that does not record its targets), expert build ≤ 50 ms (each at every
obstacle count), ≥ 20× VMAS single env; the scaling targets above.

Single core: :func:`main` pins the process to one CPU (:func:`pin_to_one_core`); the
library functions do not touch the caller's process. ``NUMBA_NUM_THREADS``,
``OMP_NUM_THREADS`` and ``MKL_NUM_THREADS`` only take effect when set before numba / numpy
load, so the command-line wrappers (``benchmarks/env_speed.py``, the bench harness) set
them to 1 first; the values found are recorded in ``details["meta"]["threads"]``.

This module owns the settings, the targets, the figures and the command line; the timers
(:func:`time_env`, :func:`time_lidar`, :func:`time_expert`, :func:`profile_env`,
:func:`machine_meta`, :func:`pin_to_one_core`) are :mod:`mrpp_agents.bench.speed.timing`'s,
re-exported here.

Run ``python -m mrpp_agents.bench.speed.env_measure [--steps 2000] [--json OUT]`` (env only, no torch), or
``python benchmarks/env_speed.py`` for the same plus the VMAS comparison.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mrpp_agents.bench.speed.report import Figure, SpeedReport, Target, dumps_details
from mrpp_agents.bench.speed.timing import (
    machine_meta,
    pin_to_one_core,
    profile_env,
    time_env,
    time_envs,
    time_expert,
    time_lidar,
)
from mrpp_env._util.validation import check_bool, check_int, check_int_tuple
from mrpp_env.config import EnvConfig

__all__ = [
    "LEGACY_TARGETS",
    "SCALES",
    "TARGET_EXPERT_MS",
    "TARGET_LABELS_OFF",
    "TARGET_LABELS_ON",
    "TARGET_RESET_MS",
    "TARGET_SCALING_RATIO",
    "TARGET_VMAS_RATIO",
    "EnvSpeedSettings",
    "env_figures",
    "env_parser",
    "env_report",
    "main",
    "measure_env",
    "run_env_cli",
    "scale_config",
    "settings_from_args",
    "time_envs",
]


TARGET_LABELS_OFF = 3000.0  # env-steps/s
TARGET_LABELS_ON = 1500.0  # env-steps/s
LEGACY_TARGETS: dict[str, float] = {"labels_off": 1000.0, "labels_on": 400.0}
"""The first round's env-steps/s targets: :func:`env_figures` judges details that do not
record their targets (``meta["targets"]``, written since the second round) by these, so
an old report keeps the verdict of its time."""
TARGET_SCALING_RATIO = 1.5  # first size's agent-steps/s over the largest's, at most
TARGET_RESET_MS = 500.0  # mean reset at the largest size

SCALES: tuple[tuple[int, float, int], ...] = ((15, 20.0, 30), (60, 40.0, 120), (240, 80.0, 480))
"""(robots, arena side in metres, obstacles) of the scaling cases: 4x robots and obstacles
per 2x side, so the density stays that of the first."""
TARGET_EXPERT_MS = 50.0  # ms per build
MEMORY_SCALE = 2
"""``EnvConfig.memory_scale`` of the obstacle-memory case (timed side by side with it off)."""
TARGET_VMAS_RATIO = 20.0  # × VMAS single env


@dataclass(frozen=True)
class EnvSpeedSettings:
    """What :func:`measure_env` runs (defaults: the paper's scene, the published run).

    ``steps`` env steps per case (each obstacle count × labels on / off); ``lidar_calls``
    lidar calls per obstacle count; ``expert_worlds`` worlds timed for the expert build;
    ``n_robots`` robots of ``lidar_rays`` rays, local maps of ``local_map_size`` cells;
    ``seed`` seeds worlds and action sampling.
    """

    steps: int = 2000
    seed: int = 0
    lidar_calls: int = 2000
    expert_worlds: int = 10
    obstacle_counts: tuple[int, ...] = (30, 40)
    n_robots: int = 15
    lidar_rays: int = 360
    local_map_size: int = 40
    scaling: bool = False
    scale_steps: int = 200

    def __post_init__(self) -> None:
        owner = "EnvSpeedSettings"
        check_bool(owner, "scaling", self.scaling)
        for name in ("steps", "lidar_calls", "expert_worlds", "n_robots", "lidar_rays",
                     "scale_steps"):  # fmt: skip
            check_int(owner, name, getattr(self, name), 1)
        check_int(owner, "seed", self.seed, 0)
        check_int(owner, "local_map_size", self.local_map_size, 2)
        counts = check_int_tuple(owner, "obstacle_counts", self.obstacle_counts, 0)
        object.__setattr__(self, "obstacle_counts", counts)

    def config(self, n_obstacles: int, expert_labels: bool) -> EnvConfig:
        """The :class:`EnvConfig` of one case."""
        return EnvConfig(
            n_obstacles=n_obstacles,
            expert_labels=expert_labels,
            n_robots=self.n_robots,
            lidar_rays=self.lidar_rays,
            local_map_size=self.local_map_size,
        )


def scale_config(
    settings: EnvSpeedSettings, robots: int, arena: float, obstacles: int
) -> EnvConfig:
    """The labels-off :class:`EnvConfig` of one scaling case."""
    return EnvConfig(
        n_robots=robots,
        arena_size=arena,
        n_obstacles=obstacles,
        expert_labels=False,
        lidar_rays=settings.lidar_rays,
        local_map_size=settings.local_map_size,
    )


def measure_env(
    settings: EnvSpeedSettings = EnvSpeedSettings(),
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run the env benchmark; returns its details (``meta`` and ``mrpp[str(N obstacles)]``
    with ``labels_on``, ``labels_off``, ``lidar`` and ``expert_build`` blocks).

    Args:
        settings: what to run.
        log: called with a progress line before each case (``None``: silent).
    """
    details: dict[str, Any] = {
        "meta": {
            **machine_meta(),
            "seed": settings.seed,
            "steps": settings.steps,
            "lidar_calls": settings.lidar_calls,
            "expert_worlds": settings.expert_worlds,
            "n_robots": settings.n_robots,
            "targets": {"labels_off": TARGET_LABELS_OFF, "labels_on": TARGET_LABELS_ON},
        },
        "mrpp": {},
    }
    start = time.perf_counter()
    for n_obs in settings.obstacle_counts:
        block: dict[str, Any] = {}
        for key, labels in (("labels_on", True), ("labels_off", False)):
            if log:
                log(
                    f"[{time.perf_counter() - start:6.1f}s] env {n_obs} obstacles, "
                    f"expert_labels={labels} ..."
                )
            block[key] = time_env(settings.config(n_obs, labels), settings.steps, settings.seed)
        if log:
            log(
                f"[{time.perf_counter() - start:6.1f}s] env {n_obs} obstacles, expert acting, "
                "physics_fast_path True and False interleaved ..."
            )
        labelled = settings.config(n_obs, True)
        configs = [labelled, labelled.replace(physics_fast_path=False)]
        timed = time_envs(configs, settings.steps, settings.seed, actions="expert")
        block["expert_acting"], block["expert_acting_pymunk"] = timed
        cfg = settings.config(n_obs, False)
        if log:
            log(
                f"[{time.perf_counter() - start:6.1f}s] env {n_obs} obstacles, labels off, "
                f"obstacle memory off and memory_scale={MEMORY_SCALE} interleaved ..."
            )
        configs = [cfg, cfg.replace(memory_scale=MEMORY_SCALE)]
        block["memory_off"], block["memory_on"] = time_envs(configs, settings.steps, settings.seed)
        if log:
            log(f"[{time.perf_counter() - start:6.1f}s] lidar + expert, {n_obs} obstacles ...")
        block["lidar"] = time_lidar(cfg, settings.seed, settings.lidar_calls)
        block["expert_build"] = time_expert(cfg, settings.seed, settings.expert_worlds)
        details["mrpp"][str(n_obs)] = block
    if settings.scaling:
        details["scaling"] = []
        for robots, arena, obstacles in SCALES:
            if log:
                log(
                    f"[{time.perf_counter() - start:6.1f}s] scaling: {robots} robots, "
                    f"{arena:g} m, {obstacles} obstacles ..."
                )
            config = scale_config(settings, robots, arena, obstacles)
            row = time_env(config, settings.scale_steps, settings.seed, resets=1)
            details["scaling"].append({"robots": robots, "arena": arena,
                                       "obstacles": obstacles, **row})  # fmt: skip
    details["meta"]["total_s"] = time.perf_counter() - start
    return details


def env_figures(details: dict[str, Any]) -> tuple[Figure, ...]:
    """The headline figures of env benchmark ``details`` (also of the raw JSON that
    ``benchmarks/env_speed.py`` wrote before figures existed: same layout)."""
    figures: list[Figure] = []
    blocks = details.get("mrpp", {})
    counts = sorted(blocks, key=int)
    targets = details.get("meta", {}).get("targets", LEGACY_TARGETS)
    for n in counts:
        b = blocks[n]
        for key, label, target in (
            ("labels_off", "labels off", targets["labels_off"]),
            ("labels_on", "labels on", targets["labels_on"]),
        ):
            subject = f"env, {label}, {n} obstacles"
            figures.append(
                Figure(subject, "env-steps/s", b[key]["env_steps_per_s"], Target(">=", target))
            )
            figures.append(Figure(subject, "agent-steps/s", b[key]["agent_steps_per_s"]))
        if "expert_acting" in b:
            fast, slow = b["expert_acting"], b["expert_acting_pymunk"]
            subject = f"env, labels on, expert acting, {n} obstacles"
            figures.append(Figure(subject, "env-steps/s", fast["env_steps_per_s"]))
            figures.append(Figure(subject, "fast-path steps", fast["fast_path_fraction"]))
            figures.append(
                Figure(
                    f"{subject}: fast path ÷ pymunk every step",
                    "×",
                    fast["env_steps_per_s"] / slow["env_steps_per_s"],
                )
            )
        if "memory_on" in b:
            figures.append(
                Figure(
                    f"env, labels off, {n} obstacles: obstacle memory off ÷ on "
                    f"(memory_scale={MEMORY_SCALE}, side by side)",
                    "×",
                    b["memory_off"]["env_steps_per_s"] / b["memory_on"]["env_steps_per_s"],
                )
            )
        figures.append(Figure(f"env reset, {n} obstacles", "ms", b["labels_on"]["reset_ms_mean"]))
        figures.append(Figure(f"lidar, {n} obstacles", "ms/call", b["lidar"]["ms_per_call"]))
        figures.append(
            Figure(
                f"expert build, {n} obstacles",
                "ms",
                b["expert_build"]["build_ms_mean"],
                Target("<=", TARGET_EXPERT_MS),
            )
        )
    scaling = details.get("scaling") or []
    for row in scaling:
        subject = (
            f"scaling, {row['robots']} robots, {row['arena']:g} m, {row['obstacles']} obstacles"
        )
        figures.append(Figure(subject, "agent-steps/s", row["agent_steps_per_s"]))
        last = row is scaling[-1]
        reset_target = Target("<=", TARGET_RESET_MS) if last else None
        figures.append(Figure(subject, "reset ms", row["reset_ms_mean"], reset_target))
    if len(scaling) > 1:
        first, last = scaling[0], scaling[-1]
        figures.append(
            Figure(
                f"scaling, {first['robots']} robots over {last['robots']} robots",
                "agent-steps/s ratio",
                first["agent_steps_per_s"] / last["agent_steps_per_s"],
                Target("<=", TARGET_SCALING_RATIO),
            )
        )
    vmas = details.get("vmas")
    if vmas and counts:
        n = str(vmas.get("mrpp_obstacles", max(counts, key=int)))
        for key in ("single", "batched"):
            r = vmas[key]
            figures.append(
                Figure(
                    f"VMAS, {n} obstacles, num_envs={r['num_envs']}",
                    "env-steps/s",
                    r["env_steps_per_s"],
                )
            )
        ratio = blocks[n]["labels_off"]["env_steps_per_s"] / vmas["single"]["env_steps_per_s"]
        figures.append(
            Figure(
                f"mrpp ÷ VMAS single env, {n} obstacles, labels off",
                "×",
                ratio,
                Target(">=", TARGET_VMAS_RATIO),
            )
        )
    return tuple(figures)


def env_report(details: dict[str, Any]) -> SpeedReport:
    """:class:`SpeedReport` of env benchmark ``details``."""
    notes = []
    skipped = details.get("meta", {}).get("vmas_skipped")
    if skipped:
        notes.append(f"VMAS comparison skipped: {skipped}")
    return SpeedReport("env", env_figures(details), dumps_details(details), tuple(notes))


# ----------------------------------------------------------------------------- command line


def env_parser(description: str | None = None, prog: str | None = None) -> argparse.ArgumentParser:
    """The env benchmark's arguments (callers may add their own)."""
    d = EnvSpeedSettings()
    parser = argparse.ArgumentParser(prog=prog, description=description or __doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=d.steps, help="env steps per case")
    parser.add_argument("--seed", type=int, default=d.seed)
    parser.add_argument("--lidar-calls", type=int, default=d.lidar_calls)
    parser.add_argument("--expert-worlds", type=int, default=d.expert_worlds)
    parser.add_argument("--json", type=Path, default=None, help="write the report here")
    parser.add_argument(
        "--skip-vmas",
        action="store_true",
        help="do not run the VMAS comparison (python -m mrpp_agents.bench.speed.env_measure never runs it)",
    )
    parser.add_argument(
        "--scaling",
        action="store_true",
        help=f"also time the scaling sizes {', '.join(f'{r}/{a:g} m/{o}' for r, a, o in SCALES)}"
        " (benchmarks/env_speed.py does)",
    )
    parser.add_argument("--scale-steps", type=int, default=d.scale_steps,
                        help="env steps per scaling size")  # fmt: skip
    parser.add_argument(
        "--profile",
        type=int,
        default=0,
        metavar="STEPS",
        help="also cProfile this many steps (most obstacles, labels on)",
    )
    return parser


def settings_from_args(args: argparse.Namespace) -> EnvSpeedSettings:
    """:class:`EnvSpeedSettings` of parsed :func:`env_parser` arguments (``ValueError``
    naming the setting on a bad value)."""
    return EnvSpeedSettings(
        steps=args.steps,
        seed=args.seed,
        lidar_calls=args.lidar_calls,
        expert_worlds=args.expert_worlds,
        scaling=args.scaling,
        scale_steps=args.scale_steps,
    )


def run_env_cli(
    settings: EnvSpeedSettings,
    json_path: Path | None = None,
    profile: int = 0,
    extend: Callable[[dict[str, Any]], None] | None = None,
) -> SpeedReport:
    """Run the env benchmark in this process pinned to one core: measure, let
    ``extend(details)`` add to the details (the VMAS half), print the figures, write the
    report to ``json_path``, and cProfile ``profile`` steps."""
    pinned = pin_to_one_core()
    details = measure_env(settings, log=lambda s: print(s, flush=True))
    details["meta"]["pinned_cpu"] = pinned
    if extend is not None:
        extend(details)
    report = env_report(details)
    print("\n" + report.format_text())
    if json_path is not None:
        report.write_json(json_path)
        print(f"wrote {json_path}")
    if profile > 0:
        profile_env(settings.config(max(settings.obstacle_counts), True), profile, settings.seed)
    return report


def main(argv: Sequence[str] | None = None, prog: str | None = None) -> int:
    """``python -m mrpp_agents.bench.speed.env_measure``: the env benchmark without VMAS (no torch needed).
    Exit 0 whether or not the targets are met; 2 on bad arguments."""
    parser = env_parser(prog=prog)
    args = parser.parse_args(argv)
    try:
        settings = settings_from_args(args)
    except ValueError as error:
        parser.error(str(error))

    def no_vmas(details: dict[str, Any]) -> None:
        details["meta"]["vmas_skipped"] = (
            "--skip-vmas"
            if args.skip_vmas
            else "python -m mrpp_agents.bench.speed.env_measure has no VMAS half (benchmarks/env_speed.py runs it)"
        )

    run_env_cli(settings, args.json, args.profile, no_vmas)
    return 0


if __name__ == "__main__":
    sys.exit(main(prog="python -m mrpp_agents.bench.speed.env_measure"))
