"""Run one episode with a policy, collect the paper's metrics, optionally record a GIF.

A *team policy* here is any callable ``policy(observations, infos) -> actions`` taking the
dicts returned by the env (keyed by live agent) and returning one action per live agent.
:func:`expert_policy` follows ``infos[agent]["expert_action"]``.

Metrics (DESIGN.md §7), per episode:

* ``success_rate`` — robots that reached their goal within ``max_cycles`` / all robots.
* ``flowtime_increase_success`` — mean over the robots that reached their goal of
  ``(l - l_expert) / l_expert``; ``flowtime_increase_all`` — the same mean over all robots
  (a robot that failed contributes the path it drove). ``l`` is the path length travelled
  and ``l_expert`` the expert's start→goal geodesic length on the static map.
* ``collisions_per_robot`` — robot-steps with ``collided`` / robots.
* ``makespan`` — steps until the last robot reached its goal (``max_cycles`` if any
  failed).
* ``revisit_rate`` — mean over robots of the share of their steps that were revisits
  (:mod:`mrpp_env.metrics`; the window is ``config.reward.revisit_window``).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mrpp_env import metrics
from mrpp_env.metrics import EpisodeRecord
from mrpp_env.rewards import revisited

TeamPolicy = Callable[[Mapping[str, Any], Mapping[str, Mapping[str, Any]]], Mapping[str, int]]


def expert_policy(observations: Mapping[str, Any], infos: Mapping[str, Mapping[str, Any]]):
    """Team policy that follows the env's expert labels (needs ``expert_labels=True``)."""
    return {agent: infos[agent]["expert_action"] for agent in observations}


@dataclass(frozen=True)
class EpisodeMetrics:
    """Metrics of one episode (see the module docstring for definitions)."""

    n_robots: int
    success_rate: float
    all_reached: bool
    flowtime_increase_success: float
    flowtime_increase_all: float
    collisions_per_robot: float
    makespan: int
    revisit_rate: float
    steps: int
    mean_path_length: float
    mean_expert_length: float
    wall_time_s: float
    record: EpisodeRecord = field(repr=False, compare=False)

    @classmethod
    def from_record(cls, record: EpisodeRecord, wall_time_s: float) -> EpisodeMetrics:
        one = [record]
        return cls(
            n_robots=record.n_robots,
            success_rate=metrics.success_rate(one),
            all_reached=bool(record.reached.all()),
            flowtime_increase_success=metrics.flowtime_increase(one, "success"),
            flowtime_increase_all=metrics.flowtime_increase(one, "all"),
            collisions_per_robot=metrics.collisions_per_robot(one),
            makespan=record.makespan,
            revisit_rate=metrics.revisit_rate(one),
            steps=record.steps,
            mean_path_length=float(record.path_length.mean()),
            mean_expert_length=float(record.expert_length.mean()),
            wall_time_s=wall_time_s,
            record=record,
        )

    def as_dict(self) -> dict[str, Any]:
        """The scalar metrics (without the raw record)."""
        return {k: v for k, v in asdict(self).items() if k != "record"}


def run_episode(
    env,
    policy: TeamPolicy = expert_policy,
    seed: int | None = None,
    options: Mapping[str, Any] | None = None,
    frames: list[np.ndarray] | None = None,
    progress: bool = False,
) -> EpisodeMetrics:
    """Run ``env`` (a :class:`mrpp_env.MRPPParallelEnv`) to the end of one episode.

    Args:
        env: the parallel env.
        policy: team policy (default: the expert).
        seed: passed to ``reset``.
        options: passed to ``reset`` (e.g. ``{"layout": layout}``).
        frames: if given, ``env.render()`` frames (rgb_array mode) are appended to it.
        progress: show a tqdm bar over steps.
    """
    start = time.perf_counter()
    observations, infos = env.reset(seed=seed, options=options)
    n = env.config.n_robots
    expert_length = np.array([infos[a]["distance_to_goal"] for a in env.possible_agents])
    path_length = np.zeros(n)
    collisions = np.zeros(n, dtype=np.int64)
    reach_step = np.full(n, -1, dtype=np.int64)
    revisits = np.zeros(n, dtype=np.int64)
    robot_steps = np.zeros(n, dtype=np.int64)
    trajectories = [[p] for p in env.positions]
    window = env.config.reward.revisit_window
    policy_seconds, decisions = 0.0, 0
    if frames is not None:
        frames.append(env.render())
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=env.config.max_cycles, desc="episode", unit="step")
    while env.agents:
        live = env.agents
        tick = time.perf_counter()
        actions = policy({a: observations[a] for a in live}, {a: infos[a] for a in live})
        policy_seconds += time.perf_counter() - tick
        decisions += len(live)
        observations, _, terminations, _, infos = env.step(actions)
        positions = env.positions
        for agent, info in infos.items():
            i = env.possible_agents.index(agent)
            trajectories[i].append(positions[i])
            robot_steps[i] += 1
            revisits[i] += revisited(trajectories[i], env.config.l_step, window)
            path_length[i] = info["path_length"]
            collisions[i] += int(info["collided"])
            if terminations[agent]:
                reach_step[i] = env.num_steps
        if frames is not None:
            frames.append(env.render())
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    record = EpisodeRecord(
        reached=reach_step >= 0,
        path_length=path_length,
        expert_length=expert_length,
        collisions=collisions,
        reach_step=reach_step,
        steps=env.num_steps,
        max_cycles=env.config.max_cycles,
        policy_seconds=policy_seconds,
        decisions=decisions,
        revisits=revisits,
        robot_steps=robot_steps,
    )
    return EpisodeMetrics.from_record(record, time.perf_counter() - start)


def save_episode_gif(
    env,
    path: str | os.PathLike,
    policy: TeamPolicy = expert_policy,
    seed: int | None = None,
    options: Mapping[str, Any] | None = None,
    fps: float | None = None,
    progress: bool = False,
) -> tuple[EpisodeMetrics, Path]:
    """Run one episode with ``policy`` and write it as an animated GIF.

    ``env`` must have ``render_mode="rgb_array"``. Returns the metrics and the path.
    """
    from mrpp_env.frames import save_gif

    if env.render_mode != "rgb_array":
        raise ValueError(f"save_episode_gif needs render_mode='rgb_array', got {env.render_mode!r}")
    frames: list[np.ndarray] = []
    metrics = run_episode(env, policy, seed=seed, options=options, frames=frames, progress=progress)
    out = save_gif(frames, path, fps=fps or env.metadata["render_fps"])
    return metrics, out
