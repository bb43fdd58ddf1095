"""The errors and output tails every bench record module shares (a leaf module: it
imports nothing of the package, so :mod:`.base`, :mod:`.summary` and :mod:`.checks`
can all use it)."""

from __future__ import annotations

import traceback
from collections.abc import Iterable

LOG_TAIL_LINES = 25
"""At most this many output / traceback lines are kept in a record's ``log_tail``."""


class RecordError(ValueError):
    """A record (or a ``results.json``) that cannot be read: names the field and value."""


class CellError(RuntimeError):
    """A cell failed with output worth keeping: ``log_tail`` goes into its record."""

    def __init__(self, message: str, log_tail: Iterable[str] = ()) -> None:
        super().__init__(message)
        self.log_tail = tuple(log_tail)


def tail_lines(text: str | None, n: int = LOG_TAIL_LINES) -> tuple[str, ...]:
    """The last ``n`` non-blank lines of ``text`` (carriage-return progress bars split)."""
    if not text:
        return ()
    lines = [ln.rstrip() for ln in text.replace("\r", "\n").splitlines() if ln.strip()]
    return tuple(lines[-n:])


def traceback_tail(error: BaseException, n: int = LOG_TAIL_LINES) -> tuple[str, ...]:
    """The last ``n`` lines of ``error``'s traceback (innermost frames and the message)."""
    return tail_lines("".join(traceback.format_exception(error)), n)


def error_line(error: BaseException) -> str:
    """``"Type: message"`` of an exception, on one line."""
    text = " ".join(str(error).split()) or "no message"
    return f"{type(error).__name__}: {text}"


__all__ = [
    "LOG_TAIL_LINES",
    "CellError",
    "RecordError",
    "error_line",
    "tail_lines",
    "traceback_tail",
]
