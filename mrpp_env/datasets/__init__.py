"""Expert data sets: generation (:mod:`.generate`), storage (:mod:`.shards`), reading
(:mod:`.reader`) and statistics (:mod:`.stats`). Numpy only; the torch ``Dataset`` is
:mod:`mrpp_agents.data`."""

from mrpp_env.datasets.generate import (
    DATASETS,
    SOURCES,
    SPLITS,
    GenerationSummary,
    dataset_config,
    generate_dataset,
)
from mrpp_env.datasets.reader import DatasetReader, Snapshot
from mrpp_env.datasets.shards import FORMAT_VERSION, ShardError

__all__ = [
    "DATASETS",
    "FORMAT_VERSION",
    "SOURCES",
    "SPLITS",
    "DatasetReader",
    "GenerationSummary",
    "ShardError",
    "Snapshot",
    "dataset_config",
    "generate_dataset",
]
