"""``make_policy`` / ``load_policy``: every policy of the paper behind one name.

=============  ===============================================================
name           policy
=============  ===============================================================
``expert``     :class:`~mrpp_agents.policy.ExpertPolicy` (the env's labels)
``greedy``     :class:`~mrpp_agents.rules.GreedyPolicy`: the move nearest the goal bearing
``greedy-safe``  the same, skipping moves its own lidar shows to be blocked
``cnn``        Mini-VGG encoder + action mapper, no communication
``graphsage``  + GraphSAGE interaction layers
``magat``      + MAGAT key-query attention layers (Li et al. 2021)
``ggnn``       + g-GNN FiLM edge-conditioned layers (Zhou et al. 2022)
``geognn``     + GeoGNN DimeConv layers (the paper); options ``edge_basis`` and
               ``angular_basis`` (see :class:`mrpp_agents.nn.GeoGNNLayer`)
=============  ===============================================================

Learned policies are :class:`~mrpp_agents.policy.TorchPolicy` objects around a
:class:`~mrpp_agents.nn.PolicyNet` (fresh weights from ``make_policy``, trained ones
from ``load_policy``). Wrap any of them in
:class:`~mrpp_agents.safety.SafeSequentialPolicy` for the paper's safe execution.
"""

from __future__ import annotations

import os
from typing import Any

from mrpp_agents.checkpoint import BEST_FILE, load_network
from mrpp_agents.nn import NETWORKS, PolicyNet
from mrpp_agents.policy import ExpertPolicy, Policy, TorchPolicy
from mrpp_agents.pretrained import PRETRAINED, pretrained_path
from mrpp_agents.rules import RULES, GreedyPolicy

POLICIES: tuple[str, ...] = ("expert", *RULES, *NETWORKS)


def make_policy(name: str, hops: int = 2, device: str = "cpu", **options: Any) -> Policy:
    """A policy by name (see the module table); ``options`` go to :class:`PolicyNet` (the
    rules take ``config=EnvConfig(...)``, the env they run in; hops is ignored)."""
    if name == "expert":
        if options:
            raise ValueError(f"the expert policy takes no options, got {sorted(options)}")
        return ExpertPolicy()
    if name in RULES:
        unknown = sorted(set(options) - {"config"})
        if unknown:
            raise ValueError(f"the {name} policy takes only a config option, got {unknown}")
        return GreedyPolicy(options.get("config"), safe=name == "greedy-safe")
    if name not in NETWORKS:
        raise ValueError(f"policy name must be one of {POLICIES}, got {name!r}")
    return TorchPolicy(PolicyNet(name, hops=hops, **options), device=device)


def load_policy(run_dir: str | os.PathLike, device: str = "cpu", which: str = BEST_FILE) -> Policy:
    """The trained policy of a run directory (:mod:`mrpp_agents.checkpoint`) or of a
    shipped pretrained name (:data:`mrpp_agents.pretrained.PRETRAINED`)."""
    if str(run_dir) in PRETRAINED:
        run_dir = pretrained_path(str(run_dir))
    return TorchPolicy(load_network(run_dir, which=which, device=device), device=device)
