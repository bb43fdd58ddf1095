"""Shared by the network tests (test_nn.py, test_learning.py): random teams and their
communication graphs as the env builds them, and seeded networks (torch is required:
the tests skip without it before importing this)."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from mrpp_agents.nn import NETWORKS, PolicyNet  # noqa: E402
from mrpp_env.graph import communication_graph  # noqa: E402

GNNS = tuple(n for n in NETWORKS if n != "cnn")
R_COM = 5.0
SMALL_MAP = 16  # a small local map keeps the CNN cheap where the map size is irrelevant


def make_graph(n: int, side: float, rng: np.random.Generator):
    """Random team of ``n`` robots in a ``side`` x ``side`` box, graph as the env builds it."""
    pos = rng.uniform(0.0, side, size=(n, 2))
    g = communication_graph(pos, np.ones(n, bool), R_COM, [f"r{i}" for i in range(n)])
    return torch.from_numpy(g.edge_index), torch.from_numpy(g.edge_attr)


def make_batch(sizes, side: float, rng: np.random.Generator, map_size: int = SMALL_MAP):
    """Flat disjoint union of teams with random maps."""
    eis, eas, offset = [], [], 0
    for n in sizes:
        ei, ea = make_graph(n, side, rng)
        eis.append(ei + offset)
        eas.append(ea)
        offset += n
    maps = torch.from_numpy((rng.random((offset, 3, map_size, map_size)) < 0.1).astype(np.float32))
    return maps, torch.cat(eis, 1), torch.cat(eas, 0)


def build(name: str, hops: int = 2, map_size: int = SMALL_MAP, seed: int = 0, **opts):
    torch.manual_seed(seed)
    return PolicyNet(name, hops=hops, map_size=map_size, r_com=R_COM, **opts).eval()


def no_edges():
    return torch.zeros(2, 0, dtype=torch.long), torch.zeros(0, 2)
