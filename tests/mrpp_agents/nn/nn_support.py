"""Shared by the network tests (test_nn.py, test_learning.py, test_controls.py): random teams and their
communication graphs as the env builds them, and seeded networks (torch is required:
the tests skip without it before importing this)."""

from __future__ import annotations

import math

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


TINY_MAP = 8


def informant_task(teams: int, seed: int):
    """Teams of 3: a receiver (node 3t), an informant (3t + 1) and a distractor (3t + 2),
    the receiver linked both ways to the other two at random (r, theta) (area-uniform
    r < 4.9 m). Every map holds sparse random obstacle cells (channel 0); only the
    informant's map holds a 2x2 mark in the goal channel, in one of 4 quadrants q. The
    receiver's label is action 2q (east, north, west, south): a function of a
    neighbour's map only, so a network that ignores its messages is at chance (1/4).

    Returns maps (3T, 3, 8, 8), edge_index, edge_attr, labels (3T,), receivers (T,)."""
    rng = np.random.default_rng(seed)
    n = 3 * teams
    maps = (rng.random((n, 3, TINY_MAP, TINY_MAP)) < 0.05).astype(np.float32)
    maps[:, 2] = 0.0
    quadrant = rng.integers(0, 4, teams)
    half = TINY_MAP // 2
    src, dst, attr = [], [], []
    for t in range(teams):
        row = (quadrant[t] // 2) * half + rng.integers(0, half - 1)
        col = (quadrant[t] % 2) * half + rng.integers(0, half - 1)
        maps[3 * t + 1, 2, row : row + 2, col : col + 2] = 1.0
        for other in (3 * t + 1, 3 * t + 2):
            r = 4.9 * math.sqrt(rng.uniform(0.01, 1.0))
            theta = rng.uniform(-math.pi, math.pi)
            back = math.atan2(-math.sin(theta), -math.cos(theta))
            src += [other, 3 * t]
            dst += [3 * t, other]
            attr += [(r, theta), (r, back)]
    labels = np.full(n, 8)
    labels[0::3] = 2 * quadrant
    return (
        torch.from_numpy(maps),
        torch.tensor([src, dst]),
        torch.tensor(attr, dtype=torch.float32),
        torch.from_numpy(labels),
        torch.arange(0, n, 3),
    )
