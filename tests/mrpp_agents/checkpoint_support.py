"""Shared by the agents' tests: a small CNN and a run directory holding it, and the BC tests' tiny
data set (torch is imported inside, so that collecting this folder does not need it)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest


@pytest.fixture(scope="module")
def net() -> Any:
    """A seeded CNN :class:`~mrpp_agents.nn.PolicyNet` (no interaction layer) of the
    default map size."""
    torch = pytest.importorskip("torch")
    from mrpp_agents.nn import PolicyNet

    torch.manual_seed(0)
    return PolicyNet("cnn", hops=0, map_size=40)


def started_run(path: Path, net: Any) -> Any:
    """A started :class:`~mrpp_agents.runs.rundir.RunDir` at ``path`` with ``net`` as its
    ``best.pt``."""
    from mrpp_agents.runs.checkpoint import BEST_FILE
    from mrpp_agents.runs.rundir import RunDir

    run = RunDir(path)
    run.start({"model": net.config(), "training": {}, "data": {}}, {"model": net.state_dict()})
    run.save(BEST_FILE, net.state_dict())
    return run


def tiny_dataset(root: Path) -> Path:
    """A 40-snapshot ``simple-grid`` data set of 5-robot teams, 4 snapshots per world
    (train 6 worlds, val 2, test 2), in ``root``: the BC tests' data."""
    import mrpp_env
    from mrpp_env.datasets import generate_dataset

    generate_dataset(
        "simple-grid",
        40,
        root,
        base_config=mrpp_env.EnvConfig(n_robots=5, n_obstacles=10),
        snapshots_per_shard=8,
        progress=False,
    )
    return root
