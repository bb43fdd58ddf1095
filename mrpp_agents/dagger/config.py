"""The settings of a DAgger run: :class:`DaggerConfig` and the ``beta`` schedule.

``beta`` is the probability that a robot executes the *expert's* action instead of the
learner's at a collection step (drawn independently per robot and team step). Round
``k`` (1, 2, ...) takes ``beta_k`` from the schedule string:

==================  ==========================================================  ==============
form                ``beta_k``                                                  example
==================  ==========================================================  ==============
``B``               ``B`` in every round                                        ``0``, ``0.3``
``exp:P``           ``P ** k`` (Ross et al. 2011's ``beta_i = p^(i-1)``, their  ``exp:0.5``
                    round ``i = 1`` being the expert data set, our round 0)
``B1,B2,...``       the ``k``-th value; the last one is kept for later rounds   ``0.5,0.2,0``
==================  ==========================================================  ==============

Every value must lie in [0, 1]. No form depends on the number of rounds, so a resume
that adds rounds gives the same betas to the rounds already planned.

Default ``"0"``: every collected action is the learner's (pure on-policy states). The
original expert data set is round 0 (``beta = 1`` in Ross et al.'s terms), and Ross
et al. report that ``beta_i = I(i = 1)`` — the expert only in the first iteration —
works best in practice; a ``beta > 0`` moves the visited states back toward the
expert's, which is what behaviour cloning already trains on.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

from mrpp_agents.data.augment import AUGMENTATIONS, Augment
from mrpp_env._util.validation import (
    check_bool,
    check_choice,
    check_float,
    check_int,
    fail,
    from_fields,
)

BETA_FORMS = "a number in [0, 1], 'exp:P' (P**k in round k) or a list 'B1,B2,...'"
"""The accepted ``beta`` forms, for messages and ``--help``."""

_OWNER = "DaggerConfig"


def beta_schedule(text: str, rounds: int) -> tuple[float, ...]:
    """``(beta_1, ..., beta_rounds)`` of schedule ``text`` (module table).

    Raises:
        ValueError: naming ``DaggerConfig.beta`` and the text, for a malformed schedule
            or a value outside [0, 1].
    """
    if not isinstance(text, str) or not text.strip():
        fail(_OWNER, "beta", BETA_FORMS, text)
    body = text.strip()
    exponential = body.startswith("exp:")
    try:
        values = [float(v) for v in (body[4:] if exponential else body).split(",")]
    except ValueError:
        fail(_OWNER, "beta", BETA_FORMS, text)
    if exponential and len(values) != 1:
        fail(_OWNER, "beta", BETA_FORMS, text)
    for value in values:
        _check_unit(value, text)
    if exponential:
        return tuple(values[0] ** k for k in range(1, rounds + 1))
    return tuple(values[min(k, len(values)) - 1] for k in range(1, rounds + 1))


def _check_unit(value: float, text: str) -> None:
    if not (math.isfinite(value) and 0.0 <= value <= 1.0):
        fail(_OWNER, "beta", f"{BETA_FORMS}, with every value in [0, 1]", text)


@dataclass(frozen=True)
class DaggerConfig:
    """Every setting of a DAgger run (stored in ``config.json``; see
    :mod:`mrpp_agents.dagger` for what each phase does).

    Collection: ``rounds`` rounds of ``episodes_per_round`` episodes on fresh training
    worlds, actions mixed with the expert by ``beta`` (module table), run inside the
    safe sequential execution when ``safety`` (the deployed system; ``False``: the
    network alone). Training: ``steps_per_round`` Adam steps per round (``lr``,
    ``weight_decay``) of ``batch_size`` team snapshots drawn uniformly from the
    aggregate, ``num_workers`` loader processes, on ``device``. Validation after
    every round: accuracy on the expert data set's val split, and closed-loop success
    on ``val_maps`` worlds of evaluation seed ``val_seed`` (never the test seed 0 of
    ``mrpp evaluate``), with the same ``safety``, in ``workers`` processes. ``seed``:
    the collection worlds, the expert mixing and the data order. ``augment``: ``"none"``
    (default), or ``"d4"``: each drawn training snapshot of the aggregate (expert data
    and collected states alike) turned by a seeded random symmetry of the square, as
    ``TrainConfig.augment`` (:mod:`mrpp_agents.data.augment`). DAgger does not copy the
    init's recipe: give ``augment="d4"`` to continue a run trained with it. Left out of
    :meth:`to_json` at its default, so the stored settings of earlier runs (and the
    bench presets' hashes) are unchanged.

    ``episodes_per_round=0`` is the **step control** of a DAgger run: the same rounds,
    Adam steps, validation and selection, on the expert data set's train split alone
    (nothing is collected, so ``beta`` and ``safety`` act only on validation). It
    continues BC for DAgger's number of steps, the control that removes only the
    on-policy data (issue 29).
    """

    rounds: int = 4
    episodes_per_round: int = 20
    beta: str = "0"
    safety: bool = True
    steps_per_round: int = 500
    batch_size: int = 16
    lr: float = 1e-3
    weight_decay: float = 1e-4
    val_maps: int = 20
    val_seed: int = 1
    workers: int = 1
    seed: int = 0
    num_workers: int = 0
    device: str = "cpu"
    augment: Augment = "none"

    def __post_init__(self) -> None:
        for name in ("rounds", "steps_per_round", "batch_size"):
            check_int(_OWNER, name, getattr(self, name), 1)
        check_int(_OWNER, "episodes_per_round", self.episodes_per_round, 0)
        for name in ("val_maps", "workers"):
            check_int(_OWNER, name, getattr(self, name), 1)
        for name in ("val_seed", "seed", "num_workers"):
            check_int(_OWNER, name, getattr(self, name), 0)
        check_float(_OWNER, "lr", self.lr)
        check_float(_OWNER, "weight_decay", self.weight_decay, strict=False)
        check_bool(_OWNER, "safety", self.safety)
        beta_schedule(self.beta, self.rounds)
        check_choice(_OWNER, "augment", self.augment, AUGMENTATIONS)
        if not isinstance(self.device, str):
            fail(_OWNER, "device", "a torch device name such as cpu or cuda", self.device)
        from mrpp_agents.runs.runtime import check_device

        check_device(self.device, f"{_OWNER}.device")

    @property
    def collects(self) -> bool:
        """Whether the rounds collect on-policy states (``False``: the step control)."""
        return self.episodes_per_round > 0

    def betas(self) -> tuple[float, ...]:
        """``(beta_1, ..., beta_rounds)``."""
        return beta_schedule(self.beta, self.rounds)

    def to_json(self) -> dict[str, Any]:
        """JSON-able fields (inverse of :meth:`from_json`); ``augment`` only when it is
        not ``"none"``."""
        out = asdict(self)
        if out["augment"] == "none":
            del out["augment"]
        return out

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> DaggerConfig:
        """From ``config.json``'s ``"training"["dagger"]`` (unknown keys are an error)."""
        return from_fields(cls, data)


RESUMABLE: dict[str, str] = {
    "rounds": "a new total number of rounds (not below the rounds done); the run goes on to it",
    "workers": "validation processes; the results do not depend on them",
    "num_workers": "loader processes; the data order does not depend on them",
    "device": "where the resumed run computes (recorded; not bit-reproducible across devices)",
}
"""The :class:`DaggerConfig` fields a resume may change, and what that means."""


__all__ = ["BETA_FORMS", "RESUMABLE", "DaggerConfig", "beta_schedule"]
