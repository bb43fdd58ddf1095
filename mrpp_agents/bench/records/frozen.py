"""Cells of the frozen-encoder protocol (presets with a ``head`` config, e.g. ``cpu``;
:mod:`mrpp_agents.frozen`):

* :class:`EncoderRecord` (stage 1) — per data set, the preset's ``stage1_model`` (the CNN
  by default: each robot's own label; ``geognn``: communication in the loop, at
  ``table2_hops``) trained end to end with the preset's ``TrainConfig`` (seed 0), then
  its encoder's features cached for every split. Reported in Table I as ``{model}
  (end-to-end)``. Why the choice matters: an encoder trained for each robot's own move
  need not keep what only a neighbour needs (the informant task under this protocol,
  ``tests/mrpp_agents/nn/test_frozen_informant.py``: 0.50–0.75 against 0.98–1.00 with a
  GeoGNN stage 1).
* :class:`HeadRecord` (stage 2) — per data set × model (and GeoGNN variant) × seed, the
  model's head (interaction layers + action mapper; the CNN: its mapper alone) trained on
  that cache with the preset's ``HeadConfig``. Its key is the Table I key of
  :class:`~mrpp_agents.bench.records.train.TrainRecord`, so closed-loop and comparison
  cells find it like a trained network; its run directory holds the whole network.

Open-loop scores of a head are computed on the cached features (equal to the whole
network's predictions, tested in ``tests/mrpp_agents/test_frozen.py``), which costs no
encoder pass.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

from mrpp_agents.bench.protocol import ABLATION_VARIANTS
from mrpp_agents.bench.records import checks, keys
from mrpp_agents.bench.records.base import RunContext
from mrpp_agents.bench.records.errors import RecordError
from mrpp_agents.bench.records.train import TrainRecord, score_predictions, score_run

if TYPE_CHECKING:
    from mrpp_agents.bench.presets import Preset

END_TO_END_ROW = "cnn (end-to-end)"
"""Table I row of the default stage 1 (the CNN)."""


@dataclass(frozen=True, kw_only=True)
class EncoderRecord(TrainRecord):
    """Stage 1 on ``data/<dataset>``: ``model`` at ``hops`` (the preset's
    ``stage1_model``; the CNN at 0 hops by default) trained end to end into
    ``runs/<key>``, its encoder's features cached in ``cache/<dataset>``.

    Key: ``encoder/{dataset}``. Results: those of a :class:`TrainRecord` plus
    ``cache_dir`` (relative to the bench folder).
    """

    kind: ClassVar[str] = "encoder"
    stage: ClassVar[int] = 1
    results: ClassVar[dict] = {**TrainRecord.results, "cache_dir": checks.text()}

    model: str = "cnn"
    hops: int = 0
    seed: int = 0
    cache_dir: str | None = None

    @property
    def key(self) -> str:
        return keys.encoder(self.dataset)

    @property
    def row(self) -> str:
        return f"{self.model} (end-to-end)"

    @classmethod
    def plan(cls, preset: Preset, only: frozenset[str]) -> list[EncoderRecord]:
        if preset.head is None or not only & {"table1", "table2", "table3"}:
            return []
        model = preset.stage1_model
        hops = 0 if model == "cnn" else preset.table2_hops
        return [cls(table="table1", dataset=ds, model=model, hops=hops) for ds in preset.datasets]

    def run(self, ctx: RunContext) -> EncoderRecord:
        # lazy: torch (the records import without it)
        from mrpp_agents.bc.train import train
        from mrpp_agents.frozen import build_cache

        data = ctx.root / "data" / self.dataset
        run_dir = ctx.root / "runs" / self.key
        result = train(
            self.model,
            data,
            run_dir,
            hops=self.hops or None,
            config=dataclasses.replace(ctx.preset.train, seed=self.seed),
            resume=(run_dir / "last.pt").exists(),
            progress=False,
        )
        cache = build_cache(run_dir, data, ctx.root / "cache" / self.dataset, progress=False)
        return self.finished(
            test_accuracy=float(result["test_accuracy"]),
            val_accuracy=float(result["best_val_accuracy"]),
            parameters=int(result["parameters"]),
            run_dir=str(run_dir.relative_to(ctx.root)),
            cache_dir=str(cache.relative_to(ctx.root)),
            **score_run(run_dir, data),
        )


@dataclass(frozen=True, kw_only=True)
class HeadRecord(TrainRecord):
    """Stage 2: the head of ``model`` (``variant``) at ``hops`` with ``seed`` trained on
    the feature cache of ``encoder/<dataset>`` into ``runs/<key>``.

    Key: the Table I key ``table1/{dataset}/{model}[-{variant}]/h{hops}/s{seed}``.
    Results: those of a :class:`TrainRecord` (``parameters`` counts the head only).
    """

    kind: ClassVar[str] = "head"
    stage: ClassVar[int] = 2

    @property
    def row(self) -> str:
        """``model``, or ``geognn (variant)`` for a GeoGNN variant."""
        return self.model if self.variant is None else f"{self.model} ({self.variant})"

    @classmethod
    def plan(cls, preset: Preset, only: frozenset[str]) -> list[HeadRecord]:
        """Data sets × (models at every hops, CNN at the first) × seeds, then the GeoGNN
        ``head_variants`` at every hops × seeds."""
        if preset.head is None or not only & {"table1", "table2", "table3"}:
            return []
        cells = []
        for ds in preset.datasets:
            for model in preset.models:
                for hops in preset.hops if model != "cnn" else preset.hops[:1]:
                    cells += [
                        cls(table="table1", dataset=ds, model=model, hops=hops, seed=s)
                        for s in preset.seeds
                    ]
            for variant in preset.head_variants:
                for hops in preset.hops:
                    cells += [
                        cls(
                            table="table1",
                            dataset=ds,
                            model="geognn",
                            hops=hops,
                            seed=s,
                            variant=variant,
                        )  # fmt: skip
                        for s in preset.seeds
                    ]
        return cells

    def inputs(self, preset: Preset) -> tuple[str, ...]:
        """The stage-1 cell of the data set, whose feature cache the head trains on."""
        return (keys.encoder(self.dataset),)

    def run(self, ctx: RunContext) -> HeadRecord:
        # lazy: torch (the records import without it)
        from mrpp_agents.frozen import head_predictions, load_cache, train_head
        from mrpp_agents.runs.checkpoint import load_network

        encoder = ctx.finished_input(keys.encoder(self.dataset))
        if encoder is None or not getattr(encoder, "cache_dir", None):
            raise RecordError(f"{self.key}: no finished encoder/{self.dataset} cell to train on")
        cache = ctx.root / encoder.cache_dir
        run_dir = ctx.root / "runs" / self.key
        assert ctx.preset.head is not None
        result = train_head(
            self.model,
            cache,
            run_dir,
            hops=self.hops,
            config=dataclasses.replace(ctx.preset.head, seed=self.seed),
            model_options=dict(ABLATION_VARIANTS[self.variant]) if self.variant else {},
            resume=(run_dir / "last.pt").exists(),
            progress=False,
        )
        net = load_network(run_dir)
        test = load_cache(cache)[1]["test"]
        return self.finished(
            test_accuracy=float(result["test_accuracy"]),
            val_accuracy=float(result["best_val_accuracy"]),
            parameters=int(result["parameters"]),
            run_dir=str(run_dir.relative_to(ctx.root)),
            **score_predictions(
                run_dir, lambda drop: head_predictions(net, test, drop), bool(net.hops)
            ),
        )
