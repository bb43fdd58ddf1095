"""Shared by the tests of the history channels (test_trail.py, test_obstacle_memory.py):
a small rollout data set, the env replayed to one of its snapshots, and the stored
state of a team at its starts."""

from __future__ import annotations

from pathlib import Path

import numpy as np

import mrpp_env
from mrpp_env import EnvConfig
from mrpp_env.datasets import DatasetReader, generate_dataset
from mrpp_env.datasets.reader import Snapshot
from mrpp_env.datasets.sources import snapshot_builder, team_record
from mrpp_env.planner import build_distance_field, expert_decisions


def rollout_dataset(root: Path, base: EnvConfig, snapshots: int, per_world: int) -> DatasetReader:
    """A ``simple-random`` expert-rollout data set of ``base`` in ``root``."""
    generate_dataset("simple-random", snapshots, root, source="rollout",
                     snapshots_per_world=per_world, base_config=base, progress=False)  # fmt: skip
    return DatasetReader(root)


def replay_to(snapshot: Snapshot) -> tuple[mrpp_env.MRPPParallelEnv, dict, dict]:
    """``(env, observations, first_memory)``: the expert episode of the snapshot's world
    replayed up to its step in a fresh env of its config; ``first_memory`` is
    ``env.memory`` right after reset."""
    layout = mrpp_env.WorldLayout(snapshot.obstacles, snapshot.starts, snapshot.goals)
    env = mrpp_env.parallel_env(snapshot.config)
    observations, infos = env.reset(options={"layout": layout})
    first_memory = env.memory
    for _ in range(snapshot.step):
        actions = {a: infos[a]["expert_action"] for a in env.agents}
        observations, _, _, _, infos = env.step(actions)
    return env, observations, first_memory


def starts_record(config: EnvConfig, seed: int, **history) -> tuple[mrpp_env.WorldLayout, dict]:
    """``(layout, record)``: a generated world (``seed``) and the :func:`team_record` of its
    team at the starts (all live, with the expert's labels, distances and costs;
    ``history``: its ``trails`` / ``memory``), ``"step"`` left out (a
    :class:`Snapshot`'s keyword)."""
    layout = mrpp_env.generate_world(config, np.random.default_rng(seed))
    n = config.n_robots
    field = build_distance_field(config, layout.obstacles, layout.goals)
    labels, distance, costs = expert_decisions(
        field, layout.starts, np.arange(n), layout.obstacles, config
    )
    record = team_record(config, snapshot_builder(config, layout.obstacles), layout.starts,
                         layout.starts, layout.goals, np.ones(n, dtype=bool), labels, distance,
                         costs, 0, **history)  # fmt: skip
    record.pop("step")
    return layout, record
