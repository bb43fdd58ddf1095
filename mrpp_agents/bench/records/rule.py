"""Rule-baseline cells: a policy that needs no learning (``greedy``, ``greedy-safe``)
scored open-loop on a data set's test split — the bar every trained model must clear
(DESIGN.md §6), in Table I of every preset."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from mrpp_agents.bench.paired import PREDICTIONS_FILE, save_predictions
from mrpp_agents.bench.records import checks, keys
from mrpp_agents.bench.records.base import CellRecord, RunContext
from mrpp_agents.bench.records.summary import Summary
from mrpp_agents.policies.rules import RULES
from mrpp_env._util.validation import check_choice
from mrpp_env.action_metrics import bootstrap
from mrpp_env.datasets import DatasetReader

if TYPE_CHECKING:
    from mrpp_agents.bench.presets import Preset


@dataclass(frozen=True, kw_only=True)
class RuleRecord(CellRecord):
    """Score rule ``rule`` (:mod:`mrpp_agents.policies.rules`, in the data set's own env config)
    on the test and validation splits of ``data/<dataset>``.

    Key: ``table1/{dataset}/{rule}``. Results: ``test_accuracy``, ``val_accuracy`` and
    ``test`` (accuracy, accuracy within 2 cm, regret, 95 % intervals over worlds); the
    test predictions go to ``runs/<key>/`` for comparison cells.

    In the report: the ``accuracy`` sections, row :attr:`rule`, in the 1-hop column (a
    rule, like the CNN, does not communicate); ``seed`` is 0 (a rule is deterministic).
    Bound to (:mod:`.checks`): its saved test predictions (``test`` and
    ``test_accuracy``, recomputed from them).
    """

    kind: ClassVar[str] = "rule"
    stage: ClassVar[int] = 1
    report_as: ClassVar[str] = "accuracy"
    _decoders: ClassVar[dict] = {"test": Summary.from_json}
    results: ClassVar[dict] = {
        "test_accuracy": checks.unit(),
        "val_accuracy": checks.unit(required=False),
        "test": checks.summary(required=False),
        "run_dir": checks.text(),
    }

    table: str = "table1"
    dataset: str
    rule: str
    seed: int = 0
    test_accuracy: float | None = None
    val_accuracy: float | None = None
    test: Summary | None = None
    run_dir: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        check_choice("RuleRecord", "table", self.table, ("table1",))
        check_choice("RuleRecord", "rule", self.rule, RULES)

    @property
    def key(self) -> str:
        return keys.rule(self.dataset, self.rule, self.table)

    @property
    def row(self) -> str:
        return self.rule

    @property
    def column(self) -> int:
        return 1

    @property
    def model(self) -> str:
        return self.rule

    @classmethod
    def plan(cls, preset: Preset, only: frozenset[str]) -> list[RuleRecord]:
        """One cell per data set × rule of the preset when Table I or II is asked for."""
        if not only & {"table1", "table2"}:
            return []
        return [cls(dataset=ds, rule=rule) for ds in preset.datasets for rule in preset.rules]

    def _predictions(self) -> str | None:
        return None if self.run_dir is None else f"{self.run_dir}/{PREDICTIONS_FILE}"

    def source_files(self, ctx: RunContext) -> list[Path]:
        return [] if self._predictions() is None else [ctx.root / self._predictions()]

    def from_sources(self, root: Path) -> dict[str, tuple[Any, str]]:
        def scores(path: Path) -> dict[str, Any]:
            values = checks.open_loop_values(path)
            return {"test": values, "test_accuracy": values["accuracy"]}

        files = [] if self._predictions() is None else [(self._predictions(), scores)]
        return checks.read_sources(root, files)

    def run(self, ctx: RunContext) -> RuleRecord:
        # lazy: torch (the records import without it)
        from mrpp_agents.evaluation.offline import policy_predictions
        from mrpp_agents.policies.registry import make_policy

        data = ctx.root / "data" / self.dataset
        policy = make_policy(self.rule, config=DatasetReader(data).config)
        test = policy_predictions(policy, data, "test")
        val = policy_predictions(policy, data, "val")
        run_dir = ctx.root / "runs" / self.key
        run_dir.mkdir(parents=True, exist_ok=True)
        save_predictions(run_dir / PREDICTIONS_FILE, test)
        scores = bootstrap(test)
        return self.finished(
            test_accuracy=scores["accuracy"]["value"],
            val_accuracy=float(val.per_robot()["accuracy"].mean()) if len(val.labels) else None,
            test=Summary.from_json(scores),
            run_dir=str(run_dir.relative_to(ctx.root)),
        )
