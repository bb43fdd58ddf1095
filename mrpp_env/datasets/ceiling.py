"""The information ceiling of a data set: how much of the expert's label can be recovered
from what a robot (and its team) actually knows.

The expert plans on the global map with the exact goal. A policy sees only its own local
map (and, through ``h`` hops of communication, its neighbours'), and the goal as the
observation gives it. For each sampled live robot the same planner
(:func:`mrpp_env.planner.build_distance_field`, :func:`~mrpp_env.planner.expert_decisions`)
relabels the state knowing only:

===========  ===================================================================================
knowledge    obstacles the planner knows
===========  ===================================================================================
``own``      those the robot's own lidar hits (at least one ray ends on them)
``1-hop``    plus those its communication neighbours' lidars hit
``2-hop``    plus those of the neighbours' neighbours
``full``     every obstacle of the world
===========  ===================================================================================

each with two goals: ``exact`` (the true goal) and ``observed`` (what the policy actually
receives: the goal decoded from its local map's goal channel by
:func:`mrpp_env.observation.decode_goal_channel` — the centre of the goal cell inside
``r_fov``; beyond it the border cell along the bearing, at ``r_fov`` with the paper's
``goal_observation="clipped"``, at the true distance with ``"exact"``).
The agreement of the relabel with the true label bounds what a CNN (``own``), a 1-hop and
a 2-hop policy can reach, and ``own`` → ``1-hop`` is the headroom communication has.

Choices (documented approximations of "what the robot knows"):

* An obstacle is known **whole** once any ray hits it (the lidar sees only part of its
  outline): this overestimates the knowledge, so the ceiling stays an upper bound.
* The arena walls are always known (the planner's arena is bounded); teammates are not
  obstacles to the expert, so hits on robots add nothing.
* Moves are checked for collisions against the known obstacles only.
* An observed target that lies inside a known (inflated) obstacle, or off the arena, is
  pulled back toward the robot, 0.1 m at a time, to the first free point (the robot
  heads for the free point nearest the goal it knows).

Agreement is scored like a policy (:mod:`mrpp_env.action_metrics`): exact and within 2 cm
of the expert's cost, with 95 % intervals over worlds.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from mrpp_env.action_metrics import Predictions, bootstrap, paired_difference
from mrpp_env.config import EnvConfig
from mrpp_env.datasets.reader import DatasetReader, Snapshot
from mrpp_env.geometry import clearance_to_static
from mrpp_env.knowledge import knowing_expert_action, obstacles_hit
from mrpp_env.observation import decode_goal_channel

__all__ = [
    "GOALS",
    "KNOWLEDGE",
    "CeilingReport",
    "hits_by_obstacle",
    "information_ceiling",
    "relabel",
]

KNOWLEDGE: tuple[str, ...] = ("own", "1-hop", "2-hop", "full")
GOALS: tuple[str, ...] = ("exact", "observed")
_PULL_BACK = 0.1  # metres per step when a clipped target is not free


def hits_by_obstacle(snapshot: Snapshot, robot: int) -> np.ndarray:
    """(M,) bool: the obstacles ``robot``'s stored lidar hits
    (:func:`mrpp_env.knowledge.obstacles_hit`)."""
    return obstacles_hit(
        snapshot.positions[robot], snapshot.lidar[robot], snapshot.obstacles, snapshot.config
    )


def _team_hops(snapshot: Snapshot) -> np.ndarray:
    """(N, N) int hop distance between live robots on the communication graph (a large
    number where unconnected or inactive)."""
    n = snapshot.config.n_robots
    graph = snapshot.graph()
    far = n + 1
    hops = np.full((n, n), far, dtype=np.int64)
    live = np.flatnonzero(snapshot.active)
    hops[live, live] = 0
    adjacency = np.zeros((n, n), dtype=bool)
    ids = graph.node_ids
    adjacency[ids[graph.edge_index[1]], ids[graph.edge_index[0]]] = True
    frontier = np.eye(n, dtype=bool) & snapshot.active[:, None]
    reached = frontier.copy()
    for h in range(1, n):
        frontier = (frontier.astype(np.int64) @ adjacency.astype(np.int64) > 0) & ~reached
        if not frontier.any():
            break
        hops[frontier] = h
        reached |= frontier
    return hops


def _free_target(position, target, config: EnvConfig, known: np.ndarray) -> np.ndarray:
    """``target``, or the first free point (clearance above the planner's inflation) on
    the way back from it to ``position`` in :data:`_PULL_BACK` steps."""
    offset = target - position
    distance = float(np.hypot(*offset))
    need = config.robot_radius + config.planner_margin
    direction = offset / max(distance, 1e-12)
    for back in np.arange(distance, 0.0, -_PULL_BACK):
        point = position + back * direction
        if clearance_to_static(point[None], known, config.arena_size)[0] > need:
            return point
    return position + min(distance, _PULL_BACK) * direction


def relabel(snapshot: Snapshot, robot: int, known: np.ndarray, goal: str, goal_channel=None) -> int:
    """The expert's action for ``robot`` when the planner knows only the obstacles
    ``known`` ((M,) bool) and the ``goal``: "exact", or "observed" (decoded from
    ``goal_channel``, the robot's (d, d) goal channel)."""
    cfg = snapshot.config
    obstacles = snapshot.obstacles[known]
    position = snapshot.positions[robot]
    target = snapshot.goals[robot]
    if goal == "observed":
        target = position + decode_goal_channel(goal_channel, cfg)
        target = _free_target(position, target, cfg, obstacles)
    elif goal != "exact":
        raise ValueError(f"goal must be one of {GOALS}, got {goal!r}")
    return knowing_expert_action(position, target, obstacles, cfg)


@dataclass(frozen=True)
class CeilingReport:
    """Agreement with the expert per (knowledge, goal).

    Attributes:
        labels: robots relabelled.
        worlds: distinct worlds they come from.
        agreement: ``{"own/exact": {"accuracy": {"value", "ci_low", "ci_high"},
            "accuracy_2cm": {...}, "regret_m": {...}}, ...}`` for every knowledge of
            :data:`KNOWLEDGE` and goal of :data:`GOALS` (empty when the split has no
            live robot).
    """

    labels: int
    worlds: int
    agreement: dict[str, dict[str, dict[str, float]]]
    headroom: dict[str, dict[str, float]]
    """``{"1-hop/observed": {"value", "ci_low", "ci_high"}, ...}``: accuracy with ``h``
    hops minus the own-view accuracy (paired over the same robots, 95 % interval over
    worlds), for 1-hop and 2-hop and each goal: the most that communication can add."""

    def to_json(self) -> dict:
        return {
            "labels": self.labels,
            "worlds": self.worlds,
            "agreement": self.agreement,
            "headroom": self.headroom,
        }


def information_ceiling(
    data: str | os.PathLike,
    split: str = "test",
    labels: int = 1000,
    seed: int = 0,
    progress: bool = False,
) -> CeilingReport:
    """Relabel up to ``labels`` live robots of ``split`` under every knowledge and goal.

    Robots are taken snapshot by snapshot in a seeded random order of the split's
    snapshots (all live robots of a snapshot), until ``labels`` are reached or the split
    is exhausted. Deterministic for a seed.
    """
    from tqdm.auto import tqdm

    reader = DatasetReader(data)
    order = np.random.default_rng(seed).permutation(reader.split_size(split))
    conditions = [f"{k}/{g}" for k in KNOWLEDGE for g in GOALS]
    actions: dict[str, list[int]] = {c: [] for c in conditions}
    truth, costs, worlds = [], [], []
    bar = tqdm(total=labels, desc=f"ceiling {split}", unit="label", disable=not progress)
    for index in order:
        if len(truth) >= labels:
            break
        snap = reader.snapshot(split, int(index))
        seen = np.stack([hits_by_obstacle(snap, i) for i in range(snap.config.n_robots)])
        hops = _team_hops(snap)
        team = snap.observations()
        for row, robot in enumerate(team.robot_ids):
            channel = team.local_map[row, 2]
            known = {
                "own": seen[robot],
                "1-hop": seen[hops[robot] <= 1].any(axis=0),
                "2-hop": seen[hops[robot] <= 2].any(axis=0),
                "full": np.ones(len(snap.obstacles), dtype=bool),
            }
            for k in KNOWLEDGE:
                for g in GOALS:
                    actions[f"{k}/{g}"].append(relabel(snap, int(robot), known[k], g, channel))
            truth.append(int(snap.labels[robot]))
            costs.append(snap.costs[robot])
            worlds.append(snap.world)
            bar.update(1)
    bar.close()
    if not truth:
        return CeilingReport(0, 0, {}, {})
    truth_a, costs_a, worlds_a = np.array(truth), np.array(costs), np.array(worlds)
    scored = {c: Predictions(np.array(actions[c]), truth_a, costs_a, worlds_a) for c in conditions}
    agreement = {c: bootstrap(p, seed=seed) for c, p in scored.items()}
    headroom = {
        f"{k}/{g}": paired_difference(scored[f"own/{g}"], scored[f"{k}/{g}"], seed=seed)["accuracy"]
        for k in ("1-hop", "2-hop")
        for g in GOALS
    }
    return CeilingReport(len(truth), len(set(worlds)), agreement, headroom)
