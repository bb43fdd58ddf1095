"""Torch data of the expert data sets (:mod:`mrpp_env.datasets`).

* :mod:`.batching` — :class:`~.batching.TeamSample` and flat team batches.
* :mod:`.loading` — data sets and loaders of a data-set folder's splits.
* :mod:`.augment` — training snapshots turned by the 8 symmetries of the square.
"""
