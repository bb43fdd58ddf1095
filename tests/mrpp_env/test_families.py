"""Tests of :mod:`mrpp_env.datasets.families`: the data-set registry."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from mrpp_env import EnvConfig, generate_world
from mrpp_env.datasets import DATASETS, FAMILY_DATASETS, PAPER_DATASETS, dataset_config
from mrpp_env.datasets.generate import world_rng

# sha256[:16] of worlds 0-2 (seed 0, 5 robots, 10 obstacles) of the first release, when
# the stream was the data set's index in sorted order: adding data sets must not move them.
PAPER_WORLDS = {
    "complex-grid": "b01787c4e8007761",
    "complex-random": "a3c914df340fc2e2",
    "simple-grid": "4abc8ab3cb879494",
    "simple-random": "3fec9ccfb47f317c",
}


@pytest.mark.parametrize("name", PAPER_DATASETS)
def test_the_paper_data_sets_keep_their_worlds(name):
    digest = hashlib.sha256()
    for w in range(3):
        layout = generate_world(
            dataset_config(name, EnvConfig(n_robots=5, n_obstacles=10)), world_rng(0, name, w)
        )
        for array in (layout.obstacles, layout.starts, layout.goals):
            digest.update(np.ascontiguousarray(array).tobytes())
    assert digest.hexdigest()[:16] == PAPER_WORLDS[name]


def test_streams_are_unique_and_below_the_evaluation_stream():
    from mrpp_agents.evaluation.worlds import EVAL_STREAM

    streams = [spec.stream for spec in DATASETS.values()]
    assert len(set(streams)) == len(streams) and max(streams) < EVAL_STREAM
    assert set(PAPER_DATASETS) | set(FAMILY_DATASETS) == set(DATASETS)


def test_walls_family_config_and_generation():
    cfg = dataset_config("walls-grid", EnvConfig(n_robots=15))
    assert (cfg.map_type, cfg.placement, cfg.goal_observation) == ("complex", "grid", "exact")
    assert cfg.n_obstacles == 45 and cfg.obstacle_lengths == (3.0, 4.0, 5.0)
    assert cfg.grid_spacing == 2.0
    assert dataset_config("walls-random").placement == "random"
    layout = generate_world(cfg, world_rng(0, "walls-grid", 0))
    assert len(layout.obstacles) == 45
    with pytest.raises(ValueError, match="walls-grid"):
        dataset_config("walls")
