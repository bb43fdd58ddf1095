"""The settings of the two experiments the harness runs beside the paper's tables.

* :class:`FinetuneGain` — does PPO fine-tuning improve a behaviour-cloned policy in
  closed loop? A preset with ``finetune`` set runs the ``finetune`` table: one PPO run
  per training seed from ``init`` (:class:`~mrpp_agents.bench.records.finetune.
  FinetuneRecord`), the init and every run's ``best.pt`` on the same test worlds
  (:class:`~mrpp_agents.bench.records.rollout.RolloutRecord`, table ``finetune``), and
  the paired differences fine-tuned − BC per seed and over the seeds
  (:class:`~mrpp_agents.bench.records.compare.CompareRecord`); the report is
  ``finetune_gain.json`` / ``finetune_gain.md`` (:mod:`mrpp_agents.bench.report.
  finetune_gain`).
* :class:`DaggerGain` — does DAgger beat behaviour cloning? Added to a preset with a
  ``dagger`` config, it also evaluates BC and DAgger without the safety layer and the
  DAgger run's last round, and adds the SR gap closed (:class:`~mrpp_agents.bench.
  records.gap.GapRecord`) and the DAgger runs' diagnostics; the report is
  ``dagger_gain.json`` / ``dagger_gain.md`` (:mod:`mrpp_agents.bench.report.
  dagger_gain`).

``benchmarks/finetune_gain.py`` and ``benchmarks/dagger_gain.py`` build these presets
from their flags and run them (``mrpp bench --preset finetune-gain`` /
``--preset dagger-gain`` run the built-in ones).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from mrpp_agents.rl.config import FinetuneConfig
from mrpp_env._util.validation import check_choice, check_int, check_int_tuple, fail

LAST_CHOICES: tuple[str, ...] = ("auto", "always", "never")
"""``DaggerGain.last``: when the report shows the DAgger run's last round beside its
``best.pt`` (``auto``: when ``best.pt`` is the init's, i.e. round 0 was kept)."""


@dataclass(frozen=True)
class FinetuneGain:
    """The fine-tuning experiment.

    Attributes:
        init: the BC policy fine-tuned and compared against: a pretrained name
            (``geognn-pretrained``) or a BC run directory.
        config: every setting of each PPO run (:class:`~mrpp_agents.rl.FinetuneConfig`;
            its ``seed`` is replaced by each of ``seeds``; its ``map_type`` is also the
            test worlds'). Validation (``eval_seed``, default 1) picks ``best.pt``; step
            0 is BC, so a run that never beats BC on validation deploys BC.
        seeds: the training seeds, one PPO run each.
        test_maps, test_seed: the test worlds (``mrpp evaluate``'s, 15 robots, inside
            the safe execution): the same for the init and every run, never used for
            selection.
    """

    init: str = "geognn-pretrained"
    config: FinetuneConfig = field(default_factory=FinetuneConfig)
    seeds: tuple[int, ...] = (0, 1, 2)
    test_maps: int = 200
    test_seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.init, str) or not self.init:
            fail("FinetuneGain", "init", "a pretrained name or a run directory", self.init)
        if not isinstance(self.config, FinetuneConfig):
            fail("FinetuneGain", "config", "a FinetuneConfig", self.config)
        seeds = check_int_tuple("FinetuneGain", "seeds", self.seeds, 0)
        if not seeds or len(set(seeds)) != len(seeds):
            fail("FinetuneGain", "seeds", "a non-empty tuple of distinct seeds", self.seeds)
        object.__setattr__(self, "seeds", seeds)
        check_int("FinetuneGain", "test_maps", self.test_maps, 1)
        check_int("FinetuneGain", "test_seed", self.test_seed, 0)

    @property
    def map_type(self) -> str:
        """The map type of the training, validation and test worlds."""
        return self.config.map_type

    def to_json(self) -> dict[str, Any]:
        return {
            "init": self.init,
            "config": self.config.to_json(),
            "seeds": list(self.seeds),
            "test_maps": self.test_maps,
            "test_seed": self.test_seed,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> FinetuneGain:
        d = dict(data)
        config = FinetuneConfig.from_json(d.pop("config", {}))
        return cls(**{**d, "seeds": tuple(d.get("seeds", (0, 1, 2)))}, config=config)


@dataclass(frozen=True)
class DaggerGain:
    """The DAgger-gain comparison (a preset with a ``dagger`` config).

    Attributes:
        safety_off_maps: closed-loop maps without the safety layer (``None``: the
            preset's ``eval_maps``): the first ones of the same evaluation stream, so
            every comparison stays paired.
        last: :data:`LAST_CHOICES` — the DAgger run's last round is always evaluated
            (a cell's plan cannot depend on a run's outcome); this says when the report
            shows it.
    """

    safety_off_maps: int | None = None
    last: str = "auto"

    def __post_init__(self) -> None:
        if self.safety_off_maps is not None:
            check_int("DaggerGain", "safety_off_maps", self.safety_off_maps, 1)
        check_choice("DaggerGain", "last", self.last, LAST_CHOICES)

    def to_json(self) -> dict[str, Any]:
        return {"safety_off_maps": self.safety_off_maps, "last": self.last}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> DaggerGain:
        return cls(**data)


__all__ = ["LAST_CHOICES", "DaggerGain", "FinetuneGain"]
