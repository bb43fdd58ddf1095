"""Metric summaries of bench records: a value with its 95 % interval, by metric name.

Used by every kind that reports metrics: closed-loop evaluations (pooled over maps),
open-loop scores on a test split (pooled over robots, intervals over worlds) and paired
differences between two policies."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from mrpp_agents.bench.records.errors import RecordError


def _float(x: Any, where: str) -> float:
    """A JSON number as a float (``RecordError`` naming ``where`` for anything else: a
    string such as ``"0.9"`` or a boolean is not a number)."""
    if not isinstance(x, (int, float)) or isinstance(x, bool):
        raise RecordError(f"summary {where} must be a number, got {type(x).__name__} {x!r}")
    return float(x)


def _opt_float(x: Any, where: str) -> float | None:
    return None if x is None else _float(x, where)


@dataclass(frozen=True)
class Estimate:
    """A metric's value and its 95 % bootstrap interval over maps (``None``: no interval).
    ``value`` may be ``nan`` (e.g. flowtime increase when no robot reached its goal)."""

    value: float
    ci_low: float | None = None
    ci_high: float | None = None

    @property
    def has_ci(self) -> bool:
        return (
            self.ci_low is not None
            and self.ci_high is not None
            and math.isfinite(self.ci_low)
            and math.isfinite(self.ci_high)
        )


@dataclass(frozen=True)
class Summary:
    """The pooled metrics of a closed-loop evaluation (``mrpp_agents.evaluation.closed_loop``'s
    ``summary``), as ``(name, Estimate)`` pairs in their original order."""

    metrics: tuple[tuple[str, Estimate], ...]

    def get(self, name: str) -> Estimate | None:
        return next((e for n, e in self.metrics if n == name), None)

    def to_json(self) -> dict[str, dict[str, float | None]]:
        return {
            n: {"value": e.value, "ci_low": e.ci_low, "ci_high": e.ci_high} for n, e in self.metrics
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Summary:
        """From ``{name: {"value", "ci_low", "ci_high"}}`` (a bare number: no interval);
        every value must be a JSON number (the interval's may be null)."""
        if not isinstance(data, dict):
            raise RecordError(f"summary must be an object of metrics, got {data!r}")
        metrics = []
        for name, m in data.items():
            if isinstance(m, dict):
                e = Estimate(
                    _float(m.get("value"), f"{name}.value"),
                    _opt_float(m.get("ci_low"), f"{name}.ci_low"),
                    _opt_float(m.get("ci_high"), f"{name}.ci_high"),
                )
            else:
                e = Estimate(_float(m, str(name)))
            metrics.append((str(name), e))
        return cls(tuple(metrics))
