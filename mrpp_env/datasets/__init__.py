"""Expert data sets: the registry (:mod:`.families`), generation (:mod:`.generate`: the
plan and the worker pool; :mod:`.sources`: the snapshot and rollout records;
:mod:`.writer`: shards and the manifest), storage (:mod:`.shards`), reading
(:mod:`.reader`), statistics (:mod:`.stats`) and the information ceiling
(:mod:`.ceiling`). Numpy only; the torch ``Dataset`` is :mod:`mrpp_agents.data.loading`."""

from mrpp_env.datasets.families import (
    DATASETS,
    FAMILY_DATASETS,
    PAPER_DATASETS,
    DatasetSpec,
    dataset_config,
)
from mrpp_env.datasets.generate import GenerationSummary, generate_dataset
from mrpp_env.datasets.reader import DatasetReader, Snapshot
from mrpp_env.datasets.shards import FORMAT_VERSION, ShardError
from mrpp_env.datasets.sources import SOURCES
from mrpp_env.datasets.writer import SPLITS

__all__ = [
    "DATASETS",
    "FAMILY_DATASETS",
    "FORMAT_VERSION",
    "PAPER_DATASETS",
    "SOURCES",
    "SPLITS",
    "DatasetReader",
    "DatasetSpec",
    "GenerationSummary",
    "ShardError",
    "Snapshot",
    "dataset_config",
    "generate_dataset",
]
