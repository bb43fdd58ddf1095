"""The team's geometric communication graph, in plain numpy (no torch).

Robots ``i`` and ``j`` (both live, ``i != j``) are linked when ``|p_j - p_i| < r_com``;
no line of sight is needed. The graph is returned in the COO layout that GNN libraries
consume (torch_geometric's ``edge_index``): edge ``e`` carries a message from
``edge_index[0, e]`` (the source, neighbour ``j``) to ``edge_index[1, e]`` (the target,
robot ``i``), with attributes ``(r_ij, theta_ij)``: ``r_ij = |p_j - p_i|`` in metres and
``theta_ij = atan2(y_j - y_i, x_j - x_i)`` in (-pi, pi], the signed world-frame bearing of
``j`` seen from ``i``. Both directions of every link are present. Edges are sorted by
target, then source.

Two equivalent constructions are provided: :func:`communication_graph` from positions
(used by :meth:`mrpp_env.MRPPParallelEnv.communication_graph`) and
:func:`graph_from_observations` from the agents' own observations (``neighbor_mask`` and
``neighbor_offset``), which is what a decentralised policy can compute; they agree up to
the float32 rounding of the observations.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CommGraph:
    """Communication graph of the live robots.

    Attributes:
        agents: the live agents' names, in ``possible_agents`` order; node ``k`` is
            ``agents[k]``.
        node_ids: (K,) int64 index of each node in ``possible_agents``.
        edge_index: (2, E) int64 node indices, row 0 source j, row 1 target i.
        edge_attr: (E, 2) float32 ``(r_ij, theta_ij)`` in metres and radians.
    """

    agents: tuple[str, ...]
    node_ids: np.ndarray
    edge_index: np.ndarray
    edge_attr: np.ndarray

    @property
    def num_nodes(self) -> int:
        return len(self.agents)

    @property
    def num_edges(self) -> int:
        return int(self.edge_index.shape[1])


def _graph(agents: Sequence[str], node_ids: np.ndarray, link: np.ndarray, offsets: np.ndarray):
    """Build a CommGraph from a (K, K) target-major link matrix and (K, K, 2) offsets
    ``offsets[i, j] = p_j - p_i``."""
    target, source = np.nonzero(link)
    vec = offsets[target, source].astype(np.float64)
    attr = np.stack([np.hypot(vec[:, 0], vec[:, 1]), np.arctan2(vec[:, 1], vec[:, 0])], axis=1)
    return CommGraph(
        agents=tuple(agents),
        node_ids=np.asarray(node_ids, dtype=np.int64),
        edge_index=np.stack([source, target]).astype(np.int64).reshape(2, -1),
        edge_attr=attr.astype(np.float32).reshape(-1, 2),
    )


def communication_graph(
    positions: np.ndarray,
    active: np.ndarray,
    r_com: float,
    possible_agents: Sequence[str],
) -> CommGraph:
    """Graph of the live robots from their positions.

    Args:
        positions: (N, 2) float64 robot centres in metres.
        active: (N,) bool live robots.
        r_com: communication radius in metres.
        possible_agents: the N agent names.
    """
    ids = np.flatnonzero(active)
    p = np.asarray(positions, dtype=np.float64)[ids]
    offsets = p[None, :, :] - p[:, None, :]
    dist = np.hypot(offsets[..., 0], offsets[..., 1])
    link = (dist < r_com) & ~np.eye(len(ids), dtype=bool)
    return _graph([possible_agents[i] for i in ids], ids, link, offsets)


def graph_from_observations(
    observations: Mapping[str, Mapping[str, np.ndarray]], possible_agents: Sequence[str]
) -> CommGraph:
    """Graph of the agents present in ``observations`` from their neighbour fields.

    Node order follows ``possible_agents``; only agents that have an observation become
    nodes, and a neighbour flagged in ``neighbor_mask`` must be one of them.
    """
    index = {a: i for i, a in enumerate(possible_agents)}
    agents = [a for a in possible_agents if a in observations]
    ids = np.array([index[a] for a in agents], dtype=np.int64)
    mask = np.stack([np.asarray(observations[a]["neighbor_mask"]) > 0 for a in agents])
    offs = np.stack([np.asarray(observations[a]["neighbor_offset"]) for a in agents])
    link = mask[:, ids]
    if int(link.sum()) != int(mask.sum()):
        raise ValueError("neighbor_mask flags a teammate that has no observation")
    return _graph(agents, ids, link, offs[:, ids])
