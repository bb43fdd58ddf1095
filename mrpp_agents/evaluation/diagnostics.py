r"""Does a GNN hear its neighbours? Measurements on real team snapshots.

Two quantities, both "paired" (the same robots with and without their links):

* :func:`neighbour_signal` -- at any point of training, how much the interaction layers'
  output changes when every edge is dropped,

  .. math::
      \rho = \frac{\lVert H(\mathcal{G}) - H(\varnothing) \rVert_F}
                  {\lVert H(\varnothing) \rVert_F}

  over the *linked* robots (those with at least one neighbour), ``H`` the features after
  the last interaction layer (:meth:`~mrpp_agents.nn.PolicyNet.interact`) on the
  encoder's features of the same snapshot. A value near 0 means the neighbours' term is
  drowned by the robot's own feature: the layer is deaf. By default the network runs in
  ``eval()`` mode (what a trained network executes); ``batch_statistics=True`` runs the
  encoder's BatchNorm on the snapshot's own statistics (what the first training steps
  see: at initialisation the running statistics are still the identity, which leaves
  the encoder's output ~40x smaller than in training), on a copy of the network so
  that its running statistics are left untouched.
* :func:`edge_drop_decisions` -- the fraction of linked robots whose argmax action
  changes when every edge is dropped (the same forward pass, end to end).

The design brief (DESIGN.md §6) asks every GNN to have :math:`\rho \ge 0.1` at
initialisation; ``benchmarks/neighbour_signal.py`` reports it for every variant and for
trained run directories.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from mrpp_agents.nn import PolicyNet

__all__ = [
    "TeamTensors",
    "edge_drop_decisions",
    "filter_profile",
    "grid_snapshots",
    "neighbour_signal",
    "no_edges",
]


@dataclass(frozen=True)
class TeamTensors:
    """One team snapshot as network inputs.

    Attributes:
        local_map: (n, C, d, d) float32 local maps of the live robots.
        edge_index: (2, E) int64 communication graph (row 0 source, row 1 target).
        edge_attr: (E, 2) float32 ``(r [m], theta [rad])``.
    """

    local_map: Tensor
    edge_index: Tensor
    edge_attr: Tensor

    @property
    def linked(self) -> Tensor:
        """(n,) bool: robots with at least one incoming edge."""
        mask = torch.zeros(self.local_map.shape[0], dtype=torch.bool)
        mask[self.edge_index[1]] = True
        return mask


def no_edges(team: TeamTensors) -> TeamTensors:
    """The same robots with every communication link removed."""
    return TeamTensors(
        team.local_map,
        team.edge_index.new_zeros(2, 0),
        team.edge_attr.new_zeros(0, 2),
    )


def grid_snapshots(count: int = 3, seed: int = 0, **overrides) -> list[TeamTensors]:
    """``count`` first-step snapshots of 15-robot grid teams (complex maps by default):
    the compact formation where every robot has several neighbours within ``r_com``."""
    import mrpp_env

    cfg = {"placement": "grid", "map_type": "complex", "expert_labels": False, **overrides}
    env = mrpp_env.parallel_env(**cfg)
    out = []
    for k in range(count):
        observations, _ = env.reset(seed=seed + k)
        graph = env.communication_graph()
        maps = np.stack([observations[a]["local_map"] for a in graph.agents])
        out.append(
            TeamTensors(
                torch.from_numpy(maps),
                torch.from_numpy(graph.edge_index),
                torch.from_numpy(graph.edge_attr),
            )
        )
    return out


@torch.no_grad()
def neighbour_signal(net: PolicyNet, team: TeamTensors, batch_statistics: bool = False) -> float:
    """:math:`\\rho` of the module docstring for one snapshot (``nan`` for a network
    without interaction layers or a team without links)."""
    if not net.hops or not bool(team.linked.any()):
        return float("nan")
    if batch_statistics:
        net = copy.deepcopy(net).train()
    was_training = net.training
    if not batch_statistics:
        net.eval()
    try:
        h0 = net.encode(team.local_map)
        net.eval()  # the interaction layers themselves have no batch-dependent parts
        with_graph = net.interact(h0, team.edge_index, team.edge_attr)
        alone = no_edges(team)
        without = net.interact(h0, alone.edge_index, alone.edge_attr)
    finally:
        net.train(was_training)
    linked = team.linked
    diff = (with_graph[linked] - without[linked]).norm()
    return float(diff / without[linked].norm().clamp_min(1e-12))


@torch.no_grad()
def edge_drop_decisions(net: PolicyNet, team: TeamTensors) -> float:
    """Fraction of linked robots whose argmax action changes when all edges are dropped."""
    if not bool(team.linked.any()):
        return float("nan")
    was_training = net.training
    net.eval()
    try:
        with_graph = net(team.local_map, team.edge_index, team.edge_attr).argmax(1)
        alone = no_edges(team)
        without = net(alone.local_map, alone.edge_index, alone.edge_attr).argmax(1)
    finally:
        net.train(was_training)
    linked = team.linked
    return float((with_graph[linked] != without[linked]).float().mean())


@torch.no_grad()
def filter_profile(
    distances: tuple[float, ...] = (0.5, 1.0, 2.0, 3.0, 4.0, 4.5, 4.95),
    cutoff_scales: tuple[float, ...] = (1.0, 1.25, 1.5, 2.0),
    angulars: tuple[str, ...] = ("legendre", "fourier"),
    seeds: int = 3,
    r_com: float = 5.0,
) -> dict:
    """RMS over channels and bearings of GeoGNN's geometric filter at initialisation,
    as a function of the neighbour's distance, for each basis cutoff ``c = cutoff_scale *
    r_com``: how loud a neighbour at distance ``r`` is before any training.

    Returns:
        ``{"distances": [...], "profiles": [{"angular", "cutoff_scale", "rms": [...]}]}``
        (``rms`` averaged over ``seeds`` initialisations).
    """
    from mrpp_agents.nn import GeoGNNLayer

    r = torch.tensor(distances, dtype=torch.float32)
    theta = torch.linspace(-np.pi, np.pi, 65)[:-1]
    rr, tt = torch.meshgrid(r, theta, indexing="ij")
    attr = torch.stack([rr.flatten(), tt.flatten()], dim=1)
    profiles = []
    for angular in angulars:
        for scale in cutoff_scales:
            rms = []
            for seed in range(seeds):
                torch.manual_seed(seed)
                layer = GeoGNNLayer(cutoff=r_com, cutoff_scale=scale, angular_basis=angular)
                filt = layer.edge_filter(attr).view(len(distances), len(theta), -1)
                rms.append(filt.pow(2).mean(dim=(1, 2)).sqrt().numpy())
            profiles.append(
                {
                    "angular": angular,
                    "cutoff_scale": scale,
                    "rms": [float(v) for v in np.mean(rms, axis=0)],
                }
            )
    return {"distances": list(distances), "profiles": profiles}
