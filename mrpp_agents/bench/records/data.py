"""Data set cells: generate one of the preset's expert data sets into ``data/<name>``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from mrpp_agents.bench.records import checks, keys
from mrpp_agents.bench.records.base import CellRecord, RunContext
from mrpp_agents.bench.records.errors import RecordError
from mrpp_agents.bench.records.frozen import EncoderRecord
from mrpp_agents.bench.records.summary import Summary
from mrpp_agents.bench.records.train import TrainRecord
from mrpp_env.datasets import generate_dataset
from mrpp_env.datasets.ceiling import information_ceiling

if TYPE_CHECKING:
    from mrpp_agents.bench.presets import Preset


@dataclass(frozen=True)
class Ceiling:
    """The information ceiling of a data set (:mod:`mrpp_env.datasets.ceiling`).

    Attributes:
        labels, worlds: test robots relabelled and the worlds they come from.
        agreement: ``(knowledge/goal, Summary of accuracy, accuracy_2cm, regret_m)``.
        headroom: ``h-hop/goal`` → accuracy gain over the own view (paired interval).
    """

    labels: int
    worlds: int
    agreement: tuple[tuple[str, Summary], ...]
    headroom: Summary

    def get(self, condition: str) -> Summary | None:
        return next((s for c, s in self.agreement if c == condition), None)

    def problem(self) -> str | None:
        """The first value that breaks :mod:`.checks`' summary rules, or ``None``."""
        for condition, s in self.agreement:
            problem = checks.summary_problem(s)
            if problem:
                return f"agreement.{condition}.{problem}"
        problem = checks.summary_problem(self.headroom, difference=True)
        return None if problem is None else f"headroom.{problem}"

    def to_json(self) -> dict[str, Any]:
        return {
            "labels": self.labels,
            "worlds": self.worlds,
            "agreement": {c: s.to_json() for c, s in self.agreement},
            "headroom": self.headroom.to_json(),
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Ceiling:
        if not isinstance(data, dict):
            raise RecordError(f"ceiling must be an object, got {data!r}")
        return cls(
            int(data["labels"]),
            int(data["worlds"]),
            tuple((c, Summary.from_json(s)) for c, s in data["agreement"].items()),
            Summary.from_json(data.get("headroom", {})),
        )


@dataclass(frozen=True, kw_only=True)
class DataRecord(CellRecord):
    """Generate data set ``dataset`` (``preset.snapshots`` snapshots, seed 0, the preset's
    ``EnvConfig`` overridden by the data set's own parameters,
    :mod:`mrpp_env.datasets.families`) into ``<root>/data/<dataset>``, then measure its
    information ceiling on ``preset.ceiling_labels`` test robots.

    Results: ``snapshots`` generated, stored ``bytes_per_snapshot`` and ``ceiling``.
    Bound to (:mod:`.checks`): the data set's ``manifest.json`` (``snapshots``).
    """

    kind: ClassVar[str] = "data"
    stage: ClassVar[int] = 0
    report_as: ClassVar[str] = "data"
    _decoders: ClassVar[dict] = {"ceiling": Ceiling.from_json}
    results: ClassVar[dict] = {
        "snapshots": checks.count(),
        "bytes_per_snapshot": checks.number(low=0.0),
        "ceiling": checks.Rule(lambda c: c.problem(), required=False),
    }

    table: str = "data"
    dataset: str
    snapshots: int | None = None
    bytes_per_snapshot: float | None = None
    ceiling: Ceiling | None = None

    @property
    def key(self) -> str:
        return keys.data(self.dataset)

    @classmethod
    def plan(cls, preset: Preset, only: frozenset[str]) -> list[DataRecord]:
        """One cell per data set that a planned training cell reads (their kinds' plans:
        planning, not a lookup)."""
        training = [*TrainRecord.plan(preset, only), *EncoderRecord.plan(preset, only)]
        needed = sorted({c.dataset for c in training})
        return [cls(dataset=ds) for ds in needed]

    def _manifest(self) -> str:
        return f"data/{self.dataset}/manifest.json"

    def source_files(self, ctx: RunContext) -> list[Path]:
        return [ctx.root / self._manifest()]

    def from_sources(self, root: Path) -> dict[str, tuple[Any, str]]:
        return checks.read_sources(
            root, [(self._manifest(), lambda p: {"snapshots": checks.json_file(p)["snapshots"]})]
        )

    def run(self, ctx: RunContext) -> DataRecord:
        root = ctx.root / "data" / self.dataset
        summary = generate_dataset(
            self.dataset,
            ctx.preset.snapshots,
            root,
            seed=0,
            base_config=ctx.preset.env,
            progress=False,
        )
        ceiling = None
        if ctx.preset.ceiling_labels:
            report = information_ceiling(root, "test", labels=ctx.preset.ceiling_labels)
            if report.labels:
                ceiling = Ceiling.from_json(report.to_json())
        return self.finished(
            snapshots=summary.snapshots,
            bytes_per_snapshot=summary.bytes_per_snapshot,
            ceiling=ceiling,
        )
