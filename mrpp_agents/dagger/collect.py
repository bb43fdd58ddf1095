"""One DAgger round's collection: the states the current policy visits, labelled by the
expert, written as a data set of its own.

Worlds
    Episode ``e`` of round ``k`` is played on ``generate_world(config,
    np.random.default_rng([seed, DAGGER_STREAM, k, e]))`` (:func:`round_rng`), which
    then draws the expert mixing of that episode. The second entropy word,
    :data:`DAGGER_STREAM` = 200, is used by nothing else: data sets use their
    registry stream (< 100, :mod:`mrpp_env.datasets.families`) and evaluation worlds
    ``mrpp_agents.evaluation.closed_loop.EVAL_STREAM`` = 100, so a collection world is never an
    evaluation (test or validation) world nor a world of the expert data set. Every
    collection world is a *training* world: all shards are of split "train".
Actions
    :class:`ExpertMixture`: each live robot executes the expert's label
    (``infos[a]["expert_action"]``) with probability ``beta``, else the learner's
    scores; with ``safety`` the mixture runs inside
    :class:`~mrpp_agents.policies.safety.SafeSequentialPolicy` (what is deployed), else alone
    (what the network does by itself). The learner runs with one torch thread
    (deterministic, and the fastest for one team step: :mod:`mrpp_agents.evaluation.closed_loop`).
States and labels
    Every state of an episode that still has a live robot is recorded
    (:func:`mrpp_env.datasets.generate.policy_rollout`), *before* the team acts on it,
    with the env's own expert labels and distances of that state and the 9 action costs
    of :func:`mrpp_env.planner.expert_decisions`, in the data set format of
    :mod:`mrpp_env.datasets.generate` (format 2, ``source = "dagger"``). Two arrays are
    added per snapshot (the reader ignores them): ``learner_actions`` (N,) int8, the
    learner's own argmax, and ``executed_actions`` (N,) int8, what the team executed
    after the mixing and the safety layer (-1 for finished robots). Their agreement with
    the labels is the learner's accuracy on its own states (``on_policy_accuracy``).
Storage
    ``{folder}/train-{i:05d}.shard`` holds :data:`EPISODES_PER_SHARD`-sized groups of
    consecutive episodes; world ids are the episode numbers ``e``. The manifest records
    the plan — data set name, source, seed, env config — and ``"dagger"``: the round,
    episodes, beta, safety, stream, the init run, the SHA-256 of the collecting
    policy's weights (:func:`state_sha256`), the run's config hash (``run_sha256``,
    :func:`mrpp_agents.dagger.provenance.run_sha256`) and the parent expert data set. A rerun
    keeps every valid shard written with the same plan and regenerates the others, so a
    round killed mid-collection resumes; a folder holding another plan is refused
    (:func:`mrpp_env.datasets.generate.open_dataset_folder`).
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

import mrpp_env
from mrpp_agents.policies.protocol import N_ACTIONS, Policy, TorchPolicy
from mrpp_agents.policies.safety import SafeSequentialPolicy
from mrpp_agents.runs.runtime import torch_threads
from mrpp_env.config import EnvConfig
from mrpp_env.datasets.shards import FORMAT_VERSION
from mrpp_env.datasets.sources import policy_rollout, rollout_record, snapshot_builder
from mrpp_env.datasets.writer import (
    finish_manifest,
    open_dataset_folder,
    reuse_shard,
    write_snapshot_shard,
)

DAGGER_STREAM = 200
"""Second entropy word of every collection world (data sets < 100, evaluation 100)."""

SOURCE = "dagger"
"""The ``source`` of a DAgger round's manifest."""

EPISODES_PER_SHARD = 2
"""Consecutive episodes per shard (at most ``2 * max_cycles`` snapshots)."""


def round_rng(seed: int, round_index: int, episode: int) -> np.random.Generator:
    """The generator of episode ``episode`` of round ``round_index`` (module docstring)."""
    return np.random.default_rng([seed, DAGGER_STREAM, round_index, episode])


def state_sha256(state: Mapping[str, torch.Tensor]) -> str:
    """SHA-256 of a state dict's names, dtypes, shapes and values (in key order)."""
    digest = hashlib.sha256()
    for name, tensor in state.items():
        t = tensor.detach().cpu().contiguous()
        digest.update(f"{name}:{t.dtype}:{tuple(t.shape)};".encode())
        digest.update(t.view(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return digest.hexdigest()


class ExpertMixture(Policy):
    """The learner's scores, except that each live robot takes the expert's label with
    probability ``beta``: one uniform draw per live robot per call, in graph node order,
    from ``rng`` (drawn even when ``beta`` is 0 or 1, so the draws do not depend on it).

    Args:
        learner: the policy being trained (its scores are computed for every robot).
        beta: probability of the expert's action, in [0, 1].
        rng: the episode's generator.

    Attributes:
        last_learner: ``{agent: learner's argmax}`` of the last call.
    """

    uses_expert_labels = True  # type: ignore[assignment]  # reads infos' expert_action

    def __init__(self, learner: Policy, beta: float, rng: np.random.Generator) -> None:
        if not 0.0 <= float(beta) <= 1.0:
            raise ValueError(f"ExpertMixture.beta must be in [0, 1], got {beta!r}")
        self.learner, self.beta, self.rng = learner, float(beta), rng
        self.last_learner: dict[str, int] = {}

    def reset(self) -> None:
        self.learner.reset()

    def scores(self, observations, graph, infos) -> dict[str, np.ndarray]:
        learned = self.learner.checked_scores(observations, graph, infos)
        draws = self.rng.random(len(graph.agents))
        out, self.last_learner = {}, {}
        for agent, u in zip(graph.agents, draws):
            scores = learned[agent]
            self.last_learner[agent] = int(np.argmax(scores))
            if u < self.beta:
                scores = np.zeros(N_ACTIONS)
                scores[int(infos[agent]["expert_action"])] = 1.0
            out[agent] = scores
        return out


def collect_episode(
    net: torch.nn.Module,
    config: EnvConfig,
    seed: int,
    round_index: int,
    episode: int,
    beta: float,
    safety: bool,
) -> tuple[int, np.ndarray, list[dict[str, np.ndarray]]]:
    """Play episode ``episode`` of round ``round_index`` and record its states.

    Returns:
        ``(episode, obstacles (M, 5), records)``: one
        :func:`~mrpp_env.datasets.generate.team_record` per state with a live robot,
        plus ``learner_actions`` and ``executed_actions`` (module docstring).
    """
    rng = round_rng(seed, round_index, episode)
    layout = mrpp_env.generate_world(config, rng)
    device = next(net.parameters()).device
    mixture = ExpertMixture(TorchPolicy(net, device=device), beta, rng)
    policy: Policy = SafeSequentialPolicy(mixture, config) if safety else mixture
    policy.reset()
    builder = snapshot_builder(config, layout.obstacles)
    n = config.n_robots
    records: list[dict[str, np.ndarray]] = []

    def act(observations, infos):
        actions = policy(observations, infos)
        learner = np.full(n, -1, dtype=np.int8)
        executed = np.full(n, -1, dtype=np.int8)
        for agent, action in actions.items():
            i = int(agent.rsplit("_", 1)[-1])
            executed[i] = action
            learner[i] = mixture.last_learner[agent]
        records[-1]["learner_actions"] = learner
        records[-1]["executed_actions"] = executed
        return actions

    for state in policy_rollout(config, layout, act):
        records.append(rollout_record(config, builder, layout, state.field, state, state.step))
    return episode, layout.obstacles, records


@dataclass(frozen=True)
class Collection:
    """What one round's collection holds (reused shards included).

    Attributes:
        folder: the round's data set folder.
        snapshots: team states recorded; episodes: episodes played.
        robot_states: live-robot states (labels) recorded.
        on_policy_accuracy: the learner's argmax = the expert's label, over those.
        executed_expert: the executed action = the expert's label, over those.
        reused_shards: shards kept from an earlier, interrupted collection.
        seconds: time spent collecting now.
    """

    folder: Path
    snapshots: int
    episodes: int
    robot_states: int
    on_policy_accuracy: float
    executed_expert: float
    reused_shards: int
    seconds: float


def round_plan(
    config: EnvConfig,
    dataset: str,
    seed: int,
    round_index: int,
    episodes: int,
    beta: float,
    safety: bool,
    provenance: Mapping[str, Any],
) -> dict[str, Any]:
    """The manifest fields of a round's data set (what a resume compares)."""
    return {
        "format_version": FORMAT_VERSION,
        "dataset": dataset,
        "source": SOURCE,
        "seed": seed,
        "config": config.to_dict(),
        "dagger": {
            "round": round_index,
            "episodes": episodes,
            "beta": beta,
            "safety": safety,
            "stream": DAGGER_STREAM,
            **provenance,
        },
    }


def collect_round(
    net: torch.nn.Module,
    folder: str | Path,
    plan: dict[str, Any],
    config: EnvConfig,
    progress: bool = False,
) -> Collection:
    """Collect (or finish collecting) the round of ``plan`` (:func:`round_plan`) with the
    network ``net`` into ``folder`` (module docstring). ``net`` is put in eval mode."""
    from tqdm.auto import tqdm

    folder = Path(folder)
    info = plan["dagger"]
    open_dataset_folder(folder, plan)
    episodes = list(range(info["episodes"]))
    groups = [
        episodes[i : i + EPISODES_PER_SHARD] for i in range(0, len(episodes), EPISODES_PER_SHARD)
    ]
    net.eval()
    entries, reused, arrays_stats = [], 0, np.zeros(3, dtype=np.int64)
    started = time.perf_counter()
    bar = tqdm(
        total=len(episodes),
        desc=f"collect round {info['round']}",
        unit="episode",
        leave=False,
        disable=not progress,
    )
    with torch_threads(1):
        for index, group in enumerate(groups):
            path = folder / f"train-{index:05d}.shard"
            meta = {**plan, "split": "train", "index": index, "worlds": group}
            entry = reuse_shard(path, "train", index, config, meta)
            if entry is None:
                worlds = [
                    collect_episode(
                        net, config, plan["seed"], info["round"], e, info["beta"], info["safety"]
                    )
                    for e in group
                ]
                entry = write_snapshot_shard(path, config, "train", index, worlds, meta)
            else:
                reused += 1
            arrays_stats += _agreement(path)
            entries.append(entry)
            bar.update(len(group))
    bar.close()
    total = sum(e["snapshots"] for e in entries)
    finish_manifest(folder, {**plan, "snapshots": total}, entries)
    robots, learner_ok, executed_ok = (int(v) for v in arrays_stats)
    return Collection(
        folder=folder,
        snapshots=total,
        episodes=len(episodes),
        robot_states=robots,
        on_policy_accuracy=learner_ok / max(1, robots),
        executed_expert=executed_ok / max(1, robots),
        reused_shards=reused,
        seconds=time.perf_counter() - started,
    )


def _agreement(path: Path) -> np.ndarray:
    """(live-robot states, learner = label, executed = label) of one shard."""
    from mrpp_env.datasets.shards import read_shard

    arrays, _ = read_shard(path)
    active = arrays["active"]
    labels = arrays["labels"][active]
    return np.array(
        [
            int(active.sum()),
            int((arrays["learner_actions"][active] == labels).sum()),
            int((arrays["executed_actions"][active] == labels).sum()),
        ],
        dtype=np.int64,
    )


__all__ = [
    "DAGGER_STREAM",
    "EPISODES_PER_SHARD",
    "SOURCE",
    "Collection",
    "ExpertMixture",
    "collect_episode",
    "collect_round",
    "round_plan",
    "round_rng",
    "state_sha256",
]
