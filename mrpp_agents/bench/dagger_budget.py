"""DAgger at a budget that can answer (issue 29): rounds until validation stops rising,
every training seed, paired with behaviour cloning on the same test worlds.

The protocol (:class:`DaggerBudget`, the defaults are the issue's minimum):

* **From each BC seed.** One DAgger run per behaviour-cloning run (``init``; a seed of
  the BC recipe, e.g. the runs of :mod:`mrpp_agents.bench.communication`), DAgger seed =
  the BC run's index in the list, on the BC run's data set, collected and validated
  inside the safe sequential execution (what is deployed), with BC's step recipe
  (``batch_size``, ``lr``, ``weight_decay``, ``augment``).
* **Rounds until validation stops rising** (:func:`stop_reason`): a run is extended one
  round at a time (:func:`mrpp_agents.dagger.dagger` with ``resume``: bit-identical to
  planning the rounds up front) and stops when its aggregate holds at least
  ``min_aggregate`` snapshots (the expert train split + every collected state) **and**
  the best round by the validation score (what ``best.pt`` holds: success rate on
  ``val_maps`` worlds of evaluation stream ``val_seed``, flowtime as tie-break) is at
  least ``patience`` rounds old — or at ``max_rounds``.
* **Step control** (:func:`step_control`): DAgger also gives each network more Adam
  steps; the control continues the same BC run for the same rounds, steps, validation
  and selection on the expert data alone, so DAgger − control removes only the
  on-policy data.
* **Test, paired** (:func:`compare`): each BC run's and each DAgger run's ``best.pt``
  on the same ``test_maps`` worlds of evaluation stream ``test_seed`` (never used for a
  selection) of each given env config, inside the safe execution; DAgger − BC with the
  two-level bootstrap over the training seeds of both sides and the worlds
  (:func:`mrpp_agents.bench.paired.closed_loop_difference`).

Everything is cached and resumable: the DAgger runs in their folders, the test episodes
in each run folder (``episodes-test-<map_type>-<maps>.npz``, via
:func:`mrpp_agents.bench.episodes.run_episodes`).
"""

from __future__ import annotations

import csv
import dataclasses
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mrpp_agents.bench.anatomy import failure_anatomy
from mrpp_agents.bench.episodes import episodes_cache_file, run_episodes
from mrpp_agents.bench.paired import closed_loop_difference
from mrpp_agents.dagger.config import DaggerConfig
from mrpp_agents.data.augment import AUGMENTATIONS
from mrpp_env._util.validation import check_choice, check_int
from mrpp_env.config import EnvConfig
from mrpp_env.metrics import EpisodeRecord

__all__ = [
    "DaggerBudget",
    "compare",
    "episodes_file",
    "extend_run",
    "read_rounds",
    "step_control",
    "stop_reason",
]

ROUNDS_FILE = "rounds.csv"


@dataclass(frozen=True)
class DaggerBudget:
    """The DAgger protocol's settings (module docstring).

    Attributes:
        episodes_per_round: collection episodes per round (fresh training worlds);
            0 in a step control (:func:`step_control`).
        steps_per_round: Adam steps on the aggregate per round.
        batch_size, lr, weight_decay, augment: the BC step recipe, continued.
        val_maps, val_seed: validation worlds of every round (selection of ``best.pt``).
        min_aggregate: snapshots the aggregate must hold before a run may stop.
        patience: rounds without a better validation score before a run stops.
        max_rounds: a run stops here whatever its curve.
        test_maps, test_seed: the paired test worlds.
        samples, bootstrap_seed: the two-level bootstrap.
    """

    episodes_per_round: int = 30
    steps_per_round: int = 500
    batch_size: int = 16
    lr: float = 1e-3
    weight_decay: float = 1e-4
    augment: str = "d4"
    val_maps: int = 50
    val_seed: int = 1
    min_aggregate: int = 20_000
    patience: int = 2
    max_rounds: int = 12
    test_maps: int = 200
    test_seed: int = 0
    samples: int = 1000
    bootstrap_seed: int = 0

    def __post_init__(self) -> None:
        owner = "DaggerBudget"
        for name in ("steps_per_round", "batch_size", "val_maps"):
            check_int(owner, name, getattr(self, name), 1)
        check_int(owner, "episodes_per_round", self.episodes_per_round, 0)
        for name in ("min_aggregate", "patience", "max_rounds", "test_maps", "samples"):
            check_int(owner, name, getattr(self, name), 1)
        check_int(owner, "val_seed", self.val_seed, 0)
        check_int(owner, "test_seed", self.test_seed, 0)
        check_choice(owner, "augment", self.augment, AUGMENTATIONS)
        if self.val_seed == self.test_seed:
            raise ValueError(
                f"DaggerBudget.val_seed must differ from test_seed (both {self.val_seed}): "
                "the test worlds are never used for a selection"
            )

    def dagger_config(self, rounds: int, seed: int, workers: int = 1) -> DaggerConfig:
        """The :class:`~mrpp_agents.dagger.DaggerConfig` of a run at ``rounds`` rounds."""
        return DaggerConfig(
            rounds=rounds,
            episodes_per_round=self.episodes_per_round,
            steps_per_round=self.steps_per_round,
            batch_size=self.batch_size,
            lr=self.lr,
            weight_decay=self.weight_decay,
            val_maps=self.val_maps,
            val_seed=self.val_seed,
            workers=workers,
            seed=seed,
            augment=self.augment,
        )


def read_rounds(run: str | os.PathLike) -> list[dict[str, str]]:
    """The rows of ``run/rounds.csv`` (round 0 first), ``[]`` before the first round."""
    path = Path(run) / ROUNDS_FILE
    if not path.exists():
        return []
    return list(csv.DictReader(path.read_text().splitlines()))


def stop_reason(rows: Sequence[Mapping[str, Any]], budget: DaggerBudget) -> str | None:
    """Why a run with these ``rounds.csv`` rows stops, or ``None`` if it goes on.

    Stops at ``max_rounds`` rounds; otherwise when the aggregate holds at least
    ``min_aggregate`` snapshots and the best round (the last row marked ``best``: the
    round ``best.pt`` holds, by the validation score) is at least ``patience`` rounds
    before the last.
    """
    if not rows:
        return None
    last = int(rows[-1]["round"])
    if last >= budget.max_rounds:
        return f"max_rounds={budget.max_rounds} reached"
    aggregate = int(rows[-1]["aggregate_snapshots"])
    if aggregate < budget.min_aggregate:
        return None
    best = max(int(r["round"]) for r in rows if str(r["best"]) == "True")
    if last - best >= budget.patience:
        return (
            f"validation stopped rising: best round {best}, {last - best} rounds without a "
            f"better score, aggregate {aggregate} >= {budget.min_aggregate}"
        )
    return None


def step_control(budget: DaggerBudget, dagger_run: str | os.PathLike) -> DaggerBudget:
    """The budget of the **step control** of a finished DAgger run: the same rounds
    (``max_rounds`` = the run's last round), Adam steps, validation and selection, with
    nothing collected (``episodes_per_round=0``: every round trains on the expert data
    alone). Started from the same BC run with the same seed, it continues BC for DAgger's
    number of steps: DAgger − its step control is the gain of the on-policy data alone.

    Raises:
        ValueError: ``dagger_run`` has no rounds or has not stopped under ``budget``.
    """
    rows = read_rounds(dagger_run)
    if stop_reason(rows, budget) is None:
        raise ValueError(
            f"step_control: {dagger_run} has not stopped under this budget "
            f"({len(rows)} rounds in {ROUNDS_FILE}); finish it first"
        )
    # min_aggregate above any data set: the control stops only at the run's last round
    return dataclasses.replace(
        budget,
        episodes_per_round=0,
        max_rounds=int(rows[-1]["round"]),
        min_aggregate=2**62,
    )


def extend_run(
    init: str | os.PathLike,
    data: str | os.PathLike,
    out: str | os.PathLike,
    budget: DaggerBudget,
    seed: int,
    workers: int = 1,
    progress: bool = True,
) -> tuple[list[dict[str, str]], str]:
    """Run (or resume) DAgger from ``init`` into ``out`` one round at a time until
    :func:`stop_reason` says stop; returns the rows and the reason."""
    from mrpp_agents.dagger import dagger  # lazy: torch

    out = Path(out)
    while True:
        rows = read_rounds(out)
        reason = stop_reason(rows, budget)
        if reason is not None:
            return rows, reason
        done = int(rows[-1]["round"]) if rows else 0
        exists = (out / "config.json").exists()
        # an interrupted round resumes at the same total; a finished one adds a round
        rounds = done + 1
        config = budget.dagger_config(rounds, seed, workers)
        dagger(init, data, out, config, resume=exists, progress=progress)
        if len(read_rounds(out)) <= len(rows):
            raise RuntimeError(f"{out}: DAgger returned without finishing round {rounds}")


def episodes_file(config: EnvConfig, budget: DaggerBudget) -> str:
    """The cache file of a run's test episodes on ``config``'s worlds."""
    return episodes_cache_file(config, budget.test_maps, budget.test_seed)


def _episodes(
    runs: Sequence[Path], config: EnvConfig, budget: DaggerBudget, progress: bool
) -> list[list[EpisodeRecord]]:
    return [
        run_episodes(
            run,
            episodes_file(config, budget),
            config,
            budget.test_maps,
            budget.test_seed,
            progress=progress,
        )
        for run in runs
    ]


def compare(
    bc: Sequence[str | os.PathLike],
    dagger_runs: Sequence[str | os.PathLike],
    configs: Mapping[str, EnvConfig],
    budget: DaggerBudget,
    progress: bool = False,
) -> dict[str, Any]:
    """DAgger − BC on each test sample of ``configs`` (``{label: env config}``), the
    training seeds of both sides resampled with the worlds; with each run's rounds and
    each side's failure anatomy per seed (:func:`mrpp_agents.bench.anatomy.
    failure_anatomy`: before = BC, after = DAgger)."""
    bc, dagger_runs = [Path(p) for p in bc], [Path(p) for p in dagger_runs]
    out: dict[str, Any] = {
        "budget": dataclasses.asdict(budget),
        "bc": [str(p) for p in bc],
        "dagger": [],
        "tests": {},
    }
    for run in dagger_runs:
        rows = read_rounds(run)
        out["dagger"].append({"run": str(run), "rounds": rows, "stop": stop_reason(rows, budget)})
    for label, config in configs.items():
        base = _episodes(bc, config, budget, progress)
        cand = _episodes(dagger_runs, config, budget, progress)
        out["tests"][label] = {
            "map_type": config.map_type,
            "maps": budget.test_maps,
            "seeds": {"bc": len(base), "dagger": len(cand)},
            "dagger - bc": closed_loop_difference(
                base, cand, budget.samples, budget.bootstrap_seed
            ),
            "anatomy": {
                "bc": [failure_anatomy(e, config.l_step) for e in base],
                "dagger": [failure_anatomy(e, config.l_step) for e in cand],
            },
        }
    return out
