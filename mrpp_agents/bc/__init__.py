"""Behaviour cloning of a :class:`~mrpp_agents.nn.PolicyNet` on an expert data set.

* :mod:`.config` — :class:`~.config.TrainConfig` and :class:`~.config.ModelSpec`.
* :mod:`.train` — :func:`~.train.train`, the resumable run.
* :mod:`.steps` — the optimizer steps, epochs and offline metrics of a split.
* :mod:`.records` — the files of a BC run directory.

The symmetry augmentation (``TrainConfig.augment``) is data: :mod:`mrpp_agents.data.augment`.
"""
