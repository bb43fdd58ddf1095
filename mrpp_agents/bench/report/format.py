"""Formatting helpers of the Markdown report: values, ``ours (paper)`` pairs, tables and
the ``[Fn]`` footnotes of failed cells."""

from __future__ import annotations

from collections.abc import Iterable

from mrpp_agents.bench.records import CellRecord
from mrpp_agents.bench.report.collect import DASH, Group


def fmt(v: float | None, percent: bool = False, digits: int = 3) -> str:
    """``v`` with ``digits`` decimals (in percent with one decimal), ``—`` for ``None``."""
    if v is None:
        return DASH
    return f"{100.0 * v:.1f}" if percent else f"{v:.{digits}f}"


def pair(ours: str, theirs: float | None, percent: bool = False) -> str:
    """``ours (paper)``."""
    return f"{ours} ({fmt(theirs, percent)})"


def md_table(header: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * len(header)) + "|"]
    return out + ["| " + " | ".join(r) + " |" for r in rows]


def md_safe(text: str, limit: int = 300) -> str:
    text = " ".join(text.split()).replace("|", "\\|")
    return text if len(text) <= limit else text[: limit - 1] + "…"


class Footnotes:
    """Numbers failed cells ``[F1]``, ``[F2]``, … in order of first mention."""

    def __init__(self) -> None:
        self.items: dict[str, tuple[str, CellRecord]] = {}

    def mark(self, record: CellRecord) -> str:
        if record.key not in self.items:
            self.items[record.key] = (f"F{len(self.items) + 1}", record)
        return f"[{self.items[record.key][0]}]"

    def marks(self, records: Iterable[CellRecord]) -> str:
        return " ".join(self.mark(r) for r in records)

    def ours(self, text: str, group: Group | None) -> str:
        """``text`` (a value) with failure marks, ``failed [Fn]``, or ``—``."""
        if group is None:
            return DASH
        if text == DASH:
            return f"failed {self.marks(group.failed)}" if group.failed else DASH
        return f"{text} {self.marks(group.failed)}" if group.failed else text
