"""The frozen-encoder protocol: cache a trained encoder's features once
(:mod:`~mrpp_agents.frozen.cache`), then train many heads — interaction layers and
action mapper — on them (:mod:`~mrpp_agents.frozen.heads`)."""

from mrpp_agents.frozen.cache import CACHE_FILE, CachedSplit, build_cache, load_cache
from mrpp_agents.frozen.heads import PROTOCOL, HeadConfig, head_predictions, train_head

__all__ = [
    "CACHE_FILE",
    "PROTOCOL",
    "CachedSplit",
    "HeadConfig",
    "build_cache",
    "head_predictions",
    "load_cache",
    "train_head",
]
