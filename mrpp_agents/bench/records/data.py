"""Data set cells: generate one of the preset's expert data sets into ``data/<name>``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

from mrpp_agents.bench.records.base import CellRecord, RunContext

if TYPE_CHECKING:
    from mrpp_agents.bench.presets import Preset


@dataclass(frozen=True, kw_only=True)
class DataRecord(CellRecord):
    """Generate data set ``dataset`` (``preset.snapshots`` snapshots, seed 0, the preset's
    ``EnvConfig`` except map type and placement) into ``<root>/data/<dataset>``.

    Results: ``snapshots`` generated and stored ``bytes_per_snapshot``.
    """

    kind: ClassVar[str] = "data"
    stage: ClassVar[int] = 0
    report_as: ClassVar[str] = "data"

    table: str = "data"
    dataset: str
    snapshots: int | None = None
    bytes_per_snapshot: float | None = None

    @property
    def key(self) -> str:
        return f"data/{self.dataset}"

    @classmethod
    def plan(cls, preset: Preset, only: frozenset[str]) -> list[DataRecord]:
        """One cell per data set that a planned training cell reads."""
        from mrpp_agents.bench.records.train import TrainRecord

        needed = sorted({c.dataset for c in TrainRecord.plan(preset, only)})
        return [cls(dataset=ds) for ds in needed]

    def run(self, ctx: RunContext) -> DataRecord:
        from mrpp_env.datasets import generate_dataset

        summary = generate_dataset(
            self.dataset,
            ctx.preset.snapshots,
            ctx.root / "data" / self.dataset,
            seed=0,
            base_config=ctx.preset.env,
            progress=False,
        )
        return self.finished(
            snapshots=summary.snapshots, bytes_per_snapshot=summary.bytes_per_snapshot
        )
