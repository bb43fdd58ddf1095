"""Closed-loop imitation with the online expert (DAgger, Ross et al. 2011).

Behaviour cloning (:mod:`mrpp_agents.bc.train`) trains on the expert's states only; in
closed loop the learned policy drifts to states the expert never visits (covariate
shift). DAgger rolls the current policy out, labels the states it visits with the
env's expert (``infos[agent]["expert_action"]``, free in this env), adds them to the
training data and trains again.

One call: :func:`dagger` ``(init, data, out, DaggerConfig(...))`` (``mrpp dagger``).

Round 0
    The init policy (a BC run directory or a ``*-pretrained`` name; its ``best.pt``)
    is validated as it is: the first ``rounds.csv`` row, the baseline.
Round k = 1 .. rounds
    1. *Collect* (:mod:`mrpp_agents.dagger.collect`): ``episodes_per_round`` episodes
       on fresh training worlds of stream :data:`DAGGER_STREAM` = 200 (data sets use
       < 100, evaluation worlds 100: never an evaluation or expert-data world), the
       learner's action replaced by the expert's with probability ``beta_k``
       (:func:`beta_schedule`), inside the safe sequential execution when ``safety``
       (default: what is deployed) or the network alone. Every visited team state is
       stored with the expert's labels, distances and the 9 action costs, as a data set
       of its own (format 2, ``source = "dagger"``, manifest with the round, beta,
       safety, the init run and the SHA-256 of the collecting weights) under
       ``OUT/data/round-{k:03d}`` -- split "train" only.
    2. *Train*: ``steps_per_round`` Adam steps on the aggregate = the expert data set's
       train split + rounds 1..k, sampled uniformly over all its snapshots (shard-block
       shuffling, :class:`~mrpp_agents.data.loading.MultiRootDataset`); the network *and* the
       optimizer are continued from the previous round (not retrained from scratch).
    3. *Validate*: accuracy on the expert data set's val split, closed-loop success on
       ``val_maps`` worlds of seed ``val_seed`` (1; the test seed of ``mrpp evaluate``
       is 0), with the same ``safety``. ``best.pt`` keeps the round with the highest
       validation SR (ties: lower flowtime increase); round 0 competes, so a DAgger run
       is never worse on validation than its init.

Choices (and why)
    * ``beta = "0"`` (default): pure on-policy states after the expert round 0, Ross et
      al.'s recommended ``beta_i = I(i = 1)``; ``exp:P`` and lists are offered.
    * ``safety = True`` (default): the states are collected where the policy is
      deployed (inside :class:`~mrpp_agents.policies.safety.SafeSequentialPolicy`); the labels
      are the expert's at those states either way, and ``--safety off`` collects what
      the network alone visits (its collisions included).
    * Continued training, uniform aggregate: each round adds its visited team states
      (about 80 per episode of 15 robots) to the expert set, so uniform sampling
      gives the new states a share that grows with the rounds; a balanced scheme
      would over-weight the first, small rounds. Retraining from scratch each round
      would multiply the cost by the number of rounds.

Files of ``OUT``: ``config.json`` (model, ``training.dagger`` = the
:class:`DaggerConfig`, ``training.init``, the data set), ``best.pt`` / ``last.pt``
(``last.pt``: network, optimizer, torch RNG, every row after the last finished
round and each finished round folder's manifest SHA-256), ``rounds.csv`` / ``progress.json`` (one row per round), ``tb/`` (TensorBoard
curves ``dagger/*`` when tensorboard is installed), ``data/round-*``. ``OUT`` is a
run directory like a BC run's: ``mrpp evaluate --policy OUT`` loads ``best.pt``.

Resume (``resume=True``): a round is the unit; a killed run continues after its last
finished round (the interrupted round's collected shards are kept when valid and the
rest re-collected with the same worlds and weights, then trained with the same data
order), so a resumed run equals an uninterrupted one. Only :data:`RESUMABLE` settings
may change. Every finished round's folder is verified against the run first (seed, round,
run config hash, collecting weights, manifest and shard SHA-256:
:mod:`mrpp_agents.dagger.provenance`); a folder of another run is refused, naming it.
"""

from mrpp_agents.dagger.collect import DAGGER_STREAM, SOURCE, ExpertMixture, collect_round
from mrpp_agents.dagger.config import BETA_FORMS, RESUMABLE, DaggerConfig, beta_schedule
from mrpp_agents.dagger.run import (
    CURVES,
    DATA_DIR,
    PROGRESS_FILE,
    ROUND_COLUMNS,
    ROUNDS_FILE,
    dagger,
    round_folder,
)

__all__ = [
    "BETA_FORMS",
    "CURVES",
    "DAGGER_STREAM",
    "DATA_DIR",
    "PROGRESS_FILE",
    "RESUMABLE",
    "ROUNDS_FILE",
    "ROUND_COLUMNS",
    "SOURCE",
    "DaggerConfig",
    "ExpertMixture",
    "beta_schedule",
    "collect_round",
    "dagger",
    "round_folder",
]
