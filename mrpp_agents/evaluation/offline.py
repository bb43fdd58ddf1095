"""Open-loop evaluation on a data-set split: what every policy predicts for the stored
team snapshots, scored by :mod:`mrpp_env.action_metrics` (exact and tie-aware accuracy,
regret, intervals over worlds).

* :func:`network_predictions` — a :class:`~mrpp_agents.nn.PolicyNet`, batched over
  teams; ``drop_edges=True`` runs it with every communication link removed (the
  edge-drop ablation: the direct evidence that a model uses its neighbours);
  ``neighbours="shuffled"`` runs it under the shuffled-neighbour control of
  :mod:`mrpp_agents.data.controls` (every sender a robot of another world's snapshot),
  as a network trained under that control is tested.
* :func:`policy_predictions` — any :class:`~mrpp_agents.policies.protocol.Policy` (rule baselines,
  user policies), snapshot by snapshot, on the same robots in the same order.

Both return :class:`mrpp_env.action_metrics.Predictions` over every live robot of the
split in split order, so two of them can be compared with
:func:`mrpp_env.action_metrics.paired_difference`.
"""

from __future__ import annotations

import os

import numpy as np
import torch

from mrpp_agents.data.controls import shuffled_batches
from mrpp_agents.data.loading import TeamSnapshotDataset, make_loader
from mrpp_agents.nn import PolicyNet
from mrpp_agents.policies.protocol import Policy
from mrpp_env.action_metrics import Predictions

__all__ = ["network_predictions", "policy_predictions"]


@torch.no_grad()
def network_predictions(
    net: PolicyNet,
    data: str | os.PathLike,
    split: str = "test",
    drop_edges: bool = False,
    device: str | torch.device = "cpu",
    batch_size: int = 64,
    neighbours: str = "own",
) -> Predictions:
    """Argmax actions of ``net`` (eval mode) for every live robot of ``split``.

    ``neighbours``: ``"own"``, or ``"shuffled"`` (the control; deterministic: the
    split's batches of ``batch_size`` teams in split order, each remapped by
    :func:`~mrpp_agents.data.controls.shuffled_batches` at the network's hops).

    Raises:
        ValueError: another ``neighbours``, or ``"shuffled"`` for a network without
            interaction layers (naming the value).
    """
    if neighbours not in ("own", "shuffled"):
        raise ValueError(f"neighbours must be 'own' or 'shuffled', got {neighbours!r}")
    if neighbours == "shuffled" and net.hops < 1:
        raise ValueError(f"neighbours='shuffled' needs a GNN: {net.name!r} has no hops")
    was_training = net.training
    net.eval()
    actions, labels, costs, worlds = [], [], [], []
    batches = make_loader(data, split, batch_size=batch_size, shuffle=False)
    if neighbours == "shuffled":
        batches = shuffled_batches(batches, net.hops)
    try:
        for batch in batches:
            batch = batch.to(device)
            edge_index, edge_attr = batch.edge_index, batch.edge_attr
            if drop_edges:
                edge_index, edge_attr = edge_index[:, :0], edge_attr[:0]
            logits = net(batch.local_map, edge_index, edge_attr)
            actions.append(logits.argmax(dim=1).cpu().numpy())
            labels.append(batch.labels.cpu().numpy())
            costs.append(batch.costs.cpu().numpy())
            worlds.append(batch.worlds[batch.batch].cpu().numpy())
    finally:
        net.train(was_training)
    return _concat(actions, labels, costs, worlds)


def policy_predictions(policy: Policy, data: str | os.PathLike, split: str = "test") -> Predictions:
    """``policy.act`` for every live robot of ``split`` (``policy.reset()`` before each
    snapshot: a snapshot is a first step). The env's ``infos`` are not available
    offline, so a policy that needs them (the expert) is refused by its own check."""
    dataset = TeamSnapshotDataset(data, split)
    agents = [f"robot_{i}" for i in range(dataset.config.n_robots)]
    actions, labels, costs, worlds = [], [], [], []
    for index in range(len(dataset)):
        snap = dataset.snapshot(index)
        team = snap.observations()
        names = [agents[i] for i in team.robot_ids]
        observations = {a: team.agent(row) for row, a in enumerate(names)}
        graph = snap.graph()
        policy.reset()
        chosen = policy.act(observations, graph, {a: {} for a in names})
        actions.append(np.array([chosen[a] for a in names], dtype=np.int64))
        labels.append(snap.labels[team.robot_ids].astype(np.int64))
        costs.append(snap.costs[team.robot_ids])
        worlds.append(np.full(len(names), snap.world, dtype=np.int64))
    return _concat(actions, labels, costs, worlds)


def _concat(actions, labels, costs, worlds) -> Predictions:
    def cat(parts, dtype, tail=()):
        return np.concatenate(parts).astype(dtype) if parts else np.zeros((0, *tail), dtype)

    return Predictions(
        actions=cat(actions, np.int64),
        labels=cat(labels, np.int64),
        costs=cat(costs, np.float64, (9,)),
        worlds=cat(worlds, np.int64),
    )
