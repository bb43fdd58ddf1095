"""Speed measurements as data: :class:`Figure` (one headline number and its
:class:`Target`) and :class:`SpeedReport` (a benchmark's figures and every measured
number as JSON ``details``). A missed target is a measurement, reported as "not met"."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mrpp_env._util.validation import check_choice, fail

_OPS: dict[str, Callable[[float, float], bool]] = {
    ">=": lambda v, b: v >= b,
    "<=": lambda v, b: v <= b,
    ">": lambda v, b: v > b,
    "<": lambda v, b: v < b,
}


@dataclass(frozen=True)
class Target:
    """A speed target ``value <op> bound`` (e.g. ``>= 1000`` env-steps/s)."""

    op: str
    bound: float

    def __post_init__(self) -> None:
        check_choice("Target", "op", self.op, tuple(_OPS))
        if not isinstance(self.bound, int | float) or isinstance(self.bound, bool):
            fail("Target", "bound", "a number", self.bound)

    def met(self, value: float) -> bool:
        """Whether ``value`` meets the target (a NaN value never does)."""
        return bool(math.isfinite(value) and _OPS[self.op](value, self.bound))

    def __str__(self) -> str:
        return f"{self.op} {self.bound:g}"


@dataclass(frozen=True)
class Figure:
    """One headline number of a speed benchmark.

    Attributes:
        subject: what was measured, e.g. ``"env, labels off, 30 obstacles"``.
        quantity: the quantity and its unit, e.g. ``"env-steps/s"``, ``"ms/call"``.
        value: the measured value (``nan`` if it could not be measured).
        target: the target it is held to, if any.
    """

    subject: str
    quantity: str
    value: float
    target: Target | None = None

    @property
    def met(self) -> bool | None:
        """``True`` / ``False`` against :attr:`target`; ``None`` without a target."""
        return None if self.target is None else self.target.met(self.value)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "subject": self.subject,
            "quantity": self.quantity,
            "value": self.value,
        }
        if self.target is not None:
            out["target"] = {"op": self.target.op, "bound": self.target.bound}
            out["met"] = self.met
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Figure:
        """Inverse of :meth:`to_json` (``met`` is recomputed, not trusted)."""
        target = data.get("target")
        return cls(
            subject=str(data["subject"]),
            quantity=str(data["quantity"]),
            value=float(data["value"]),
            target=None if target is None else Target(str(target["op"]), float(target["bound"])),
        )

    def describe(self) -> str:
        """``subject: value quantity`` and the target verdict, for one line of text."""
        text = f"{self.subject}: {format_value(self.value)} {self.quantity}"
        if self.target is not None:
            text += f" (target {self.target}: {'met' if self.met else 'NOT MET'})"
        return text


@dataclass(frozen=True)
class SpeedReport:
    """What one speed benchmark measured.

    Attributes:
        benchmark: its name (``"env"``, ``"data"``, ``"policy"``).
        figures: the headline numbers, with their targets.
        details: every measured number with its seed, counts, configs and versions, as
            JSON text (immutable; :attr:`details_dict` parses it).
        notes: remarks on the run (e.g. a part that was skipped and why).
    """

    benchmark: str
    figures: tuple[Figure, ...]
    details: str = "{}"
    notes: tuple[str, ...] = ()

    @property
    def details_dict(self) -> dict[str, Any]:
        return json.loads(self.details)

    @property
    def missed(self) -> tuple[Figure, ...]:
        """The figures whose target was not met."""
        return tuple(f for f in self.figures if f.met is False)

    @property
    def targets_met(self) -> bool | None:
        """``True`` when every target was met, ``False`` if one was not, ``None`` when the
        benchmark has no targets."""
        if all(f.target is None for f in self.figures):
            return None
        return not self.missed

    def to_json(self) -> dict[str, Any]:
        return {
            "benchmark": self.benchmark,
            "targets_met": self.targets_met,
            "figures": [f.to_json() for f in self.figures],
            "notes": list(self.notes),
            "details": self.details_dict,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> SpeedReport:
        return cls(
            benchmark=str(data["benchmark"]),
            figures=tuple(Figure.from_json(f) for f in data["figures"]),
            details=dumps_details(data.get("details", {})),
            notes=tuple(str(n) for n in data.get("notes", ())),
        )

    def format_text(self) -> str:
        """An aligned text table of the figures, the targets not met and the notes."""
        rows = [(f.subject, f.quantity, format_value(f.value), _verdict(f)) for f in self.figures]
        header = ("measured", "figure", "value", "target")
        widths = [max(len(r[i]) for r in [header, *rows]) for i in range(4)]
        lines = [f"{self.benchmark} speed"]
        for r in [header, tuple("-" * w for w in widths), *rows]:
            lines.append(
                "  ".join(
                    c.ljust(w) if i != 2 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths))
                ).rstrip()
            )
        if self.missed:
            lines.append(
                f"targets not met: {len(self.missed)} of "
                f"{sum(f.target is not None for f in self.figures)}"
            )
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)

    def write_json(self, path: str | os.PathLike) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_json(), indent=1) + "\n")


def _verdict(f: Figure) -> str:
    if f.target is None:
        return ""
    return f"{f.target}: {'met' if f.met else 'NOT MET'}"


def dumps_details(details: Any) -> str:
    """Canonical JSON text of a details object (sorted keys, so equal details compare equal)."""
    return json.dumps(details, sort_keys=True, default=str)


def format_value(value: float) -> str:
    """A figure's value for a table: integers with thousands separators, otherwise 4
    significant digits (``nan`` as ``—``)."""
    if not math.isfinite(value):
        return "—"
    if float(value).is_integer() and abs(value) >= 1:
        return f"{int(value):,}"
    if abs(value) >= 1000:
        return f"{value:,.0f}"
    return f"{value:.4g}"
