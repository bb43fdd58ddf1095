"""DAgger-gain cells (presets with ``dagger_gain``): how much of BC's success-rate gap to
the expert a DAgger run closes, ``(SR_dagger − SR_bc) / (SR_expert − SR_bc)``, on the
same test worlds, with a paired bootstrap interval (the same resampled maps for all
three), and the expert's metrics on those worlds.

The three policies' closed-loop cells (:class:`~mrpp_agents.bench.records.rollout.
RolloutRecord`: the expert, BC and the DAgger run, with or without the safety layer) are
this cell's declared inputs; the rows of the report (:mod:`mrpp_agents.bench.report.
dagger_gain`) take BC's and DAgger's metrics from those cells and DAgger − BC from the
comparison cell (:class:`~mrpp_agents.bench.records.compare.CompareRecord`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from mrpp_agents.bench.bootstrap import SAMPLES, draw
from mrpp_agents.bench.paired import EPISODES_FILE, load_episodes
from mrpp_agents.bench.records import checks, keys
from mrpp_agents.bench.records.base import CellRecord, RunContext
from mrpp_agents.bench.records.keys import EXPERT
from mrpp_agents.bench.records.summary import Summary
from mrpp_env.metrics import METRICS, EpisodeRecord, summarize

if TYPE_CHECKING:
    from mrpp_agents.bench.presets import Preset


def gap_closed(
    expert: Sequence[EpisodeRecord],
    bc: Sequence[EpisodeRecord],
    dagger: Sequence[EpisodeRecord],
    samples: int = SAMPLES,
    seed: int = 0,
) -> tuple[float, float, float]:
    """``(SR_d − SR_b) / (SR_e − SR_b)`` on maps ``m`` of the three (equal-length)
    record lists, and its paired percentile bootstrap interval (2.5 and 97.5 % of the
    finite resample values; the maps drawn as :func:`~mrpp_agents.bench.bootstrap.draw`
    draws worlds, one network per policy). ``nan`` where the expert is no better than BC
    (no gap)."""
    sr = METRICS["success_rate"]

    def ratio(picks) -> float:
        e, b, d = (sr([r[i] for i in picks]) for r in (expert, bc, dagger))
        return (d - b) / (e - b) if e - b > 1e-12 else float("nan")

    value = ratio(range(len(bc)))
    picks = draw(len(bc), 1, 1, samples, seed).worlds
    values = np.array([ratio(row) for row in picks])
    values = values[np.isfinite(values)]
    if not len(values):
        return value, float("nan"), float("nan")
    return value, float(np.percentile(values, 2.5)), float(np.percentile(values, 97.5))


@dataclass(frozen=True, kw_only=True)
class GapRecord(CellRecord):
    """The SR gap to the expert that the DAgger run of (``map_type``, ``model``,
    ``hops``) closes (``last``: its last round; ``safety``: with the safety layer), on
    the first ``maps`` worlds that all three cells have (the expert may have more).

    Key: ``gap/{map_type}/{model}/h{hops}[/last][/safety-off]``. Results: ``maps``,
    ``gap_closed`` and its interval ``gap_ci_low`` / ``gap_ci_high`` (:func:`gap_closed`,
    bootstrap seed ``preset.eval_seed``), and ``expert``: the expert's metrics on those
    maps (intervals over maps, as ``mrpp evaluate``'s). Bound to (:mod:`.checks`): the
    three cells' ``episodes.npz``.
    """

    kind: ClassVar[str] = "gap"
    stage: ClassVar[int] = 5
    report_as: ClassVar[str] = "data"
    _decoders: ClassVar[dict] = {"expert": Summary.from_json}
    results: ClassVar[dict] = {
        "maps": checks.count(),
        "gap_closed": checks.number_or_nan(),
        "gap_ci_low": checks.number_or_nan(),
        "gap_ci_high": checks.number_or_nan(),
        "expert": checks.summary(),
    }

    table: str = "table2"
    map_type: str
    model: str
    hops: int
    last: bool = False
    safety: bool = True
    maps: int | None = None
    gap_closed: float | None = None
    gap_ci_low: float | None = None
    gap_ci_high: float | None = None
    expert: Summary | None = None

    @property
    def key(self) -> str:
        return keys.gap(self.map_type, self.model, self.hops, self.last, self.safety)

    @classmethod
    def plan(cls, preset: Preset, only: frozenset[str]) -> list[GapRecord]:
        gain = preset.dagger_gain
        if gain is None or "table2" not in only:
            return []
        lasts = (False,) if gain.last == "never" else (False, True)
        return [
            cls(
                map_type=m,
                model=model,
                last=last,
                safety=safety,
                hops=preset.table2_hops if model != "cnn" else preset.hops[0],
            )  # fmt: skip
            for m in preset.eval_map_types
            for model in preset.closed_loop_models
            for safety in (True, False)
            for last in lasts
        ]

    def inputs(self, preset: Preset) -> tuple[str, ...]:
        """The expert's, BC's and the DAgger run's closed-loop cells, in that order."""
        m, s = self.map_type, self.safety
        return (
            keys.rollout("table2", m, EXPERT),
            keys.rollout("table2", m, self.model, self.hops, safety=s),
            keys.rollout(
                "table2", m, self.model, self.hops, dagger=True, last=self.last, safety=s
            ),  # fmt: skip
        )

    def source_files(self, ctx: RunContext) -> list[Path]:
        return [ctx.root / "runs" / k / EPISODES_FILE for k in self.inputs(ctx.preset)]

    def run(self, ctx: RunContext) -> GapRecord:
        sides = []
        for key, path in zip(self.inputs(ctx.preset), self.source_files(ctx)):
            if ctx.finished_input(key) is None or not path.is_file():
                raise RuntimeError(f"no finished closed-loop run {key}")
            sides.append(load_episodes(path))
        n = min(len(s) for s in sides)
        expert, bc, dagger = (s[:n] for s in sides)
        seed = ctx.preset.eval_seed
        value, low, high = gap_closed(expert, bc, dagger, seed=seed)
        return self.finished(maps=n, gap_closed=value, gap_ci_low=low, gap_ci_high=high,
                             expert=Summary.from_json(summarize(expert, seed=seed)))  # fmt: skip
