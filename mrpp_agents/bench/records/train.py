"""Training cells: one behaviour-cloning run of Table I (a model on a data set) or of
the Table III ablation (GeoGNN with one edge-basis variant)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from mrpp_agents.bench.paired import (
    PREDICTIONS_FILE,
    PREDICTIONS_NO_EDGES_FILE,
    save_predictions,
)
from mrpp_agents.bench.protocol import ABLATION_VARIANTS
from mrpp_agents.bench.records import checks, keys
from mrpp_agents.bench.records.base import CellRecord, RunContext
from mrpp_agents.bench.records.summary import Summary
from mrpp_env._util.validation import check_choice
from mrpp_env.action_metrics import bootstrap, paired_difference

if TYPE_CHECKING:
    from mrpp_agents.bench.presets import Preset
    from mrpp_env.action_metrics import Predictions

TRAIN_TABLES: tuple[str, ...] = ("table1", "table3")


@dataclass(frozen=True, kw_only=True)
class TrainRecord(CellRecord):
    """Train ``model`` at ``hops`` with ``seed`` on ``data/<dataset>`` into ``runs/<key>``
    with the preset's ``TrainConfig`` (its seed replaced by ``seed``); ``variant`` names a
    Table III option set of :data:`mrpp_agents.bench.presets.ABLATION_VARIANTS`.

    Key: ``{table}/{dataset}/{model}[-{variant}]/h{hops}/s{seed}``. Results:
    ``test_accuracy``, ``val_accuracy`` (best over training), ``parameters`` and
    ``run_dir`` (relative to the bench folder, so the folder can move); ``test``: the
    best checkpoint's accuracy, accuracy within 2 cm and regret on the test split with
    95 % intervals over worlds (:mod:`mrpp_env.action_metrics`), and for a GNN
    ``test_no_edges`` (the same with every edge dropped at test time) and ``edge_drop``
    (no edges − with edges, paired on the same robots). The run directory also keeps
    the test predictions (:mod:`mrpp_agents.bench.paired`) for comparison cells. A
    resumed cell continues from the run's ``last.pt``.

    In the report: the ``accuracy`` sections, row :attr:`row`, hops column :attr:`column`.
    Bound to (:mod:`.checks`): the run's ``test_metrics.json`` (``test_accuracy``,
    ``best_val_accuracy``, ``parameters``) and its saved test predictions (``test``,
    ``test_no_edges``, recomputed from them).
    """

    kind: ClassVar[str] = "train"
    stage: ClassVar[int] = 1
    report_as: ClassVar[str] = "accuracy"
    _decoders: ClassVar[dict] = {
        "test": Summary.from_json,
        "test_no_edges": Summary.from_json,
        "edge_drop": Summary.from_json,
    }
    results: ClassVar[dict] = {
        "test_accuracy": checks.unit(),
        "val_accuracy": checks.unit(),
        "parameters": checks.count(),
        "run_dir": checks.text(),
        "test": checks.summary(required=False),
        "test_no_edges": checks.summary(required=False),
        "edge_drop": checks.summary(required=False, difference=True),
    }

    dataset: str
    model: str
    hops: int
    seed: int
    variant: str | None = None
    test_accuracy: float | None = None
    val_accuracy: float | None = None
    parameters: int | None = None
    run_dir: str | None = None
    test: Summary | None = None
    test_no_edges: Summary | None = None
    edge_drop: Summary | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        check_choice("TrainRecord", "table", self.table, TRAIN_TABLES)

    @property
    def name(self) -> str:
        """``model`` or ``model-variant``."""
        return keys.model_name(self.model, self.variant)

    @property
    def key(self) -> str:
        return keys.train(self.table, self.dataset, self.model, self.hops, self.seed, self.variant)

    @property
    def row(self) -> str:
        """The report row: the model (Table I) or the variant (Table III)."""
        return self.model if self.table == "table1" else (self.variant or "bbf-sbf")

    @property
    def column(self) -> int:
        """The report's hops column: CNN has no interaction layer (its ``hops`` is
        ignored and it is trained once), so it sits in the 1-hop column, as in the paper."""
        return 1 if self.model == "cnn" else self.hops

    @classmethod
    def plan(cls, preset: Preset, only: frozenset[str]) -> list[TrainRecord]:
        """Table I cells (datasets × models × hops × seeds; CNN at the first hops only)
        when Table I or II is asked for; Table III cells (variants × seeds on
        ``ablation_dataset`` at ``ablation_hops``) when Table III is. None in a
        frozen-encoder preset (:mod:`.frozen` trains its Table I cells; its GeoGNN
        variants are Table I heads)."""
        if preset.head is not None:
            return []
        cells = []
        if only & {"table1", "table2"}:
            for ds in preset.datasets:
                for model in preset.models:
                    for hops in preset.hops if model != "cnn" else preset.hops[:1]:
                        cells += [
                            cls(table="table1", dataset=ds, model=model, hops=hops, seed=s)
                            for s in preset.seeds
                        ]
        if "table3" in only:
            for variant in preset.ablation_variants:
                cells += [
                    cls(
                        table="table3",
                        dataset=preset.ablation_dataset,
                        model="geognn",
                        hops=preset.ablation_hops,
                        seed=s,
                        variant=variant,
                    )
                    for s in preset.seeds
                ]
        return cells

    def _run_files(self) -> dict[str, Any]:
        """Run file (relative to the bench folder) → reader of the fields it gives."""
        from mrpp_agents.bc.records import TEST_FILE  # lazy: torch (the records import without it)

        if self.run_dir is None:
            return {}

        def test_metrics(path: Path) -> dict[str, Any]:
            metrics = checks.json_file(path)
            return {
                "test_accuracy": metrics["test_accuracy"],
                "val_accuracy": metrics["best_val_accuracy"],
                "parameters": metrics["parameters"],
            }

        return {
            f"{self.run_dir}/{TEST_FILE}": test_metrics,
            f"{self.run_dir}/{PREDICTIONS_FILE}": lambda p: {"test": checks.open_loop_values(p)},
            f"{self.run_dir}/{PREDICTIONS_NO_EDGES_FILE}": (
                lambda p: {"test_no_edges": checks.open_loop_values(p)}
            ),
        }

    def source_files(self, ctx: RunContext) -> list[Path]:
        return [ctx.root / f for f in self._run_files()]

    def from_sources(self, root: Path) -> dict[str, tuple[Any, str]]:
        return checks.read_sources(root, self._run_files().items())

    def run(self, ctx: RunContext) -> TrainRecord:
        from mrpp_agents.bc.train import train  # lazy: torch

        run_dir = ctx.root / "runs" / self.key
        result = train(
            self.model,
            ctx.root / "data" / self.dataset,
            run_dir,
            hops=self.hops,
            config=dataclasses.replace(ctx.preset.train, seed=self.seed),
            model_options=dict(ABLATION_VARIANTS[self.variant]) if self.variant else {},
            resume=(run_dir / "last.pt").exists(),
            progress=False,
        )
        return self.finished(
            test_accuracy=float(result["test_accuracy"]),
            val_accuracy=float(result["best_val_accuracy"]),
            parameters=int(result["parameters"]),
            run_dir=str(run_dir.relative_to(ctx.root)),
            **score_run(run_dir, ctx.root / "data" / self.dataset),
        )


def score_run(run_dir, data) -> dict[str, Summary | None]:
    """Open-loop scores of a run's best checkpoint on ``data``'s test split, with and
    (for a GNN) without its edges (:func:`score_predictions` of the whole network)."""
    # lazy: torch (the records import without it)
    from mrpp_agents.evaluation.offline import network_predictions
    from mrpp_agents.runs.checkpoint import load_network

    net = load_network(run_dir)
    return score_predictions(
        run_dir,
        lambda drop: network_predictions(net, data, "test", drop_edges=drop),
        bool(net.hops),
    )


def score_predictions(
    run_dir, predict: Callable[[bool], Predictions], has_edges: bool
) -> dict[str, Summary | None]:
    """The ``test``, ``test_no_edges`` and ``edge_drop`` fields of a :class:`TrainRecord`
    from ``predict(drop_edges)`` (test-split predictions); saves both predictions into
    ``run_dir`` for comparison cells. Without edges (``has_edges`` false: the CNN) only
    ``test`` is scored."""
    with_edges = predict(False)
    save_predictions(run_dir / PREDICTIONS_FILE, with_edges)
    out: dict[str, Summary | None] = {
        "test": Summary.from_json(bootstrap(with_edges)),
        "test_no_edges": None,
        "edge_drop": None,
    }
    if has_edges:
        alone = predict(True)
        save_predictions(run_dir / PREDICTIONS_NO_EDGES_FILE, alone)
        out["test_no_edges"] = Summary.from_json(bootstrap(alone))
        out["edge_drop"] = Summary.from_json(paired_difference(with_edges, alone))
    return out
