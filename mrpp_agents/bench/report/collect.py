"""Collect a bench folder's typed records into the groups the report renders.

Records are grouped by where their kind says they belong
(:attr:`~mrpp_agents.bench.records.CellRecord.report_as`):

* ``accuracy`` — ``(table, dataset, row, column)`` → :class:`Group` of training-like
  cells (``test_accuracy``, ``val_accuracy``, ``seed``);
* ``rollout`` — ``(table, map_type, row, column)`` → :class:`Group` of closed-loop cells
  (``summary``, ``maps``);
* ``compare`` — :class:`~mrpp_agents.bench.records.CompareRecord` s;
* ``speed`` and ``data`` — lists of records.

A new kind that fills rows of an existing table only needs those attributes (``row``,
``column`` and the values); a kind for a new table also needs a renderer
(:mod:`.markdown`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from mrpp_agents.bench.records import CellRecord, DataRecord, SpeedRecord
from mrpp_agents.bench.results import BenchResults

DASH = "—"
"""Printed for a cell that was not run (or a paper cell that the paper leaves empty)."""


def finite(x: Any) -> float | None:
    """``x`` as a finite float, else ``None``."""
    if x is None or isinstance(x, bool):
        return None
    v = float(x)
    return v if math.isfinite(v) else None


@dataclass(frozen=True)
class SeedStats:
    """Accuracy of one cell over its seeds (Table I/III protocol).

    Attributes:
        best: max over ok seeds — the value the paper's protocol reports.
        mean, std, low, high: mean, population standard deviation, min and max over ok
            seeds.
        n: number of ok seeds with a value.
        best_seed: the seed that gave ``best`` (``None`` if unknown).
    """

    best: float
    mean: float
    std: float
    low: float
    high: float
    n: int
    best_seed: int | None = None


def seed_stats(values: Sequence[Any], seeds: Sequence[Any] | None = None) -> SeedStats | None:
    """Best-of-seeds statistics of ``values`` (non-finite values ignored); ``None`` if empty."""
    pairs = [(finite(v), s) for v, s in zip(values, seeds or [None] * len(values))]
    pairs = [(v, s) for v, s in pairs if v is not None]
    if not pairs:
        return None
    vals = [v for v, _ in pairs]
    mean = sum(vals) / len(vals)
    std = math.sqrt(sum((v - mean) ** 2 for v in vals) / len(vals))
    i = max(range(len(vals)), key=vals.__getitem__)
    seed = pairs[i][1]
    return SeedStats(
        vals[i], mean, std, min(vals), max(vals), len(vals), None if seed is None else int(seed)
    )


@dataclass(frozen=True)
class MetricStats:
    """A closed-loop metric over a group's ok cells: the mean value, the envelope of the
    cells' 95 % intervals (``None`` if none had one) and the number of cells."""

    value: float
    low: float | None
    high: float | None
    n: int


@dataclass
class Group:
    """All records of one table entry (over seeds): ``ok`` and ``failed`` ones."""

    ok: list[Any] = field(default_factory=list)
    failed: list[Any] = field(default_factory=list)

    def add(self, record: CellRecord) -> None:
        if record.ok:
            self.ok.append(record)
        elif record.failed:
            self.failed.append(record)

    def accuracy(self, name: str = "test_accuracy") -> SeedStats | None:
        return seed_stats([getattr(r, name) for r in self.ok], [r.seed for r in self.ok])

    def mean(self, name: str) -> float | None:
        vals = [v for v in (finite(getattr(r, name, None)) for r in self.ok) if v is not None]
        return sum(vals) / len(vals) if vals else None

    def metric(self, name: str) -> MetricStats | None:
        """Mean over ok cells of metric ``name`` and the envelope of their intervals."""
        vals, lows, highs = [], [], []
        for r in self.ok:
            e = r.metric(name)
            if e is None or finite(e.value) is None:
                continue
            vals.append(e.value)
            lows.append(finite(e.ci_low))
            highs.append(finite(e.ci_high))
        if not vals:
            return None
        lo = min((x for x in lows if x is not None), default=None)
        hi = max((x for x in highs if x is not None), default=None)
        return MetricStats(sum(vals) / len(vals), lo, hi, len(vals))


GroupKey = tuple[str, str, str, Any]
"""``(table, dataset or map type, row, column)``."""


@dataclass
class Collected:
    """The records of a :class:`BenchResults`, grouped for the report (module docstring)."""

    results: BenchResults
    accuracy: dict[GroupKey, Group] = field(default_factory=dict)
    rollout: dict[GroupKey, Group] = field(default_factory=dict)
    compare: list[CellRecord] = field(default_factory=list)
    speed: list[SpeedRecord] = field(default_factory=list)
    data: list[DataRecord] = field(default_factory=list)
    other: list[CellRecord] = field(default_factory=list)

    def table(self, section: str, table: str) -> dict[tuple[str, str, Any], Group]:
        """``(dataset or map type, row, column)`` → group of ``table``'s ``section``."""
        groups = self.accuracy if section == "accuracy" else self.rollout
        return {k[1:]: g for k, g in groups.items() if k[0] == table}

    @property
    def records(self) -> tuple[CellRecord, ...]:
        return self.results.records


def collect(results: BenchResults) -> Collected:
    """Group ``results``' records (module docstring)."""
    col = Collected(results)
    for r in results.records:
        if r.report_as == "accuracy":
            col.accuracy.setdefault((r.table, r.dataset, r.row, r.column), Group()).add(r)
        elif r.report_as == "rollout":
            col.rollout.setdefault((r.table, r.map_type, r.row, r.column), Group()).add(r)
        elif r.report_as == "compare":
            col.compare.append(r)
        elif r.report_as == "speed":
            col.speed.append(r)
        elif r.report_as == "data":
            col.data.append(r)
        else:
            col.other.append(r)
    return col


def ordered(preferred: Sequence[Any], seen: Iterable[Any]) -> list[Any]:
    """``preferred`` items that were seen, in order, then the other seen ones."""
    seen = list(dict.fromkeys(s for s in seen if s is not None))
    return [p for p in preferred if p in seen] + [s for s in seen if s not in preferred]
