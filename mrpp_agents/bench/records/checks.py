"""What a cell record must prove before it is resumed or reported: one generic checker
driven by each kind's declarations.

Each kind (:mod:`.base`) declares, next to its fields:

* :attr:`~.base.CellRecord.results` — ``{field: Rule}``: what each result field must
  hold (:func:`unit`, :func:`count`, :func:`number`, :func:`text`, :func:`summary`, …);
  a rule is ``required`` (the default) when the field must not be ``None`` in an ``"ok"``
  record;
* :meth:`~.base.CellRecord.source_files` — the run files the record summarises (e.g.
  the run directory's ``test_metrics.json``, ``episodes.npz``);
* :meth:`~.base.CellRecord.from_sources` — the record's numbers as those files say
  them (read, or recomputed from them).

:func:`check_values` (every record read, also from a ``results.json``): every declared
field of an ``"ok"`` record has the declared type — numbers are JSON numbers, never
strings or booleans —, is finite, rates (accuracies, success rates: :data:`RATES`)
lie in [0, 1] (a difference of them in [-1, 1]), and a summary's value lies inside its
own 95 % interval (a percentile interval of these pooled estimates contains them).
:func:`check_sources` (a record read from a bench folder: resume, other cells, report):
the record file is ``cells/<key>.json`` of its own key; ``preset_sha256`` is the
running preset's; every file of ``sources`` still has its recorded SHA-256; and the
numbers of :meth:`~.base.CellRecord.from_sources` equal the record's (relative
tolerance :data:`TOLERANCE`). :func:`seal` fills ``sources`` and ``preset_sha256`` when
a cell finishes. Every failure is a :class:`~.errors.RecordError` naming the record file
and the field, so the harness reruns the cell and the report lists it as unreadable:
a record whose numbers disagree with its run's files is never reported.

A record written before provenance (no ``sources``) is compared against those of its
run files that exist.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mrpp_agents.bench.paired import load_episodes, load_predictions
from mrpp_agents.bench.records.base import CellRecord, RunContext
from mrpp_agents.bench.records.errors import RecordError
from mrpp_agents.bench.records.summary import Summary
from mrpp_env.action_metrics import bootstrap
from mrpp_env.metrics import METRICS

if TYPE_CHECKING:
    from mrpp_agents.bench.presets import Preset

RATES: frozenset[str] = frozenset(("accuracy", "accuracy_2cm", "success_rate", "all_success_rate"))
"""Summary metrics that are fractions (in [0, 1]; their differences in [-1, 1])."""

TOLERANCE = 1e-9
"""Relative tolerance of a recomputed number (and of a value against its interval)."""


@dataclass(frozen=True)
class Rule:
    """What a result field holds: ``check(value)`` returns the problem or ``None``;
    ``required``: the field must be set in an ``"ok"`` record."""

    check: Callable[[Any], str | None]
    required: bool = True


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _number(x: Any, low: float = -math.inf, high: float = math.inf) -> str | None:
    if not _is_number(x):
        return f"must be a number, got {type(x).__name__} {x!r}"
    if not math.isfinite(x):
        return f"must be finite, got {x!r}"
    if not low <= x <= high:
        return f"must lie in [{low:g}, {high:g}], got {x!r}"
    return None


def unit(required: bool = True) -> Rule:
    """A fraction in [0, 1] (an accuracy, a success rate)."""
    return Rule(lambda x: _number(x, 0.0, 1.0), required)


def number(required: bool = True, low: float = -math.inf) -> Rule:
    """A finite number (at least ``low``)."""
    return Rule(lambda x: _number(x, low), required)


def number_or_nan(required: bool = True) -> Rule:
    """A number, finite or ``nan`` (undefined, e.g. a ratio of a zero gap)."""
    return Rule(lambda x: None if _is_number(x) and math.isnan(x) else _number(x), required)


def json_text(required: bool = True) -> Rule:
    """A string holding JSON (a record's free-form details)."""
    return Rule(lambda x: _json_problem(x), required)


def _json_problem(x: Any) -> str | None:
    if not isinstance(x, str):
        return f"must be JSON text, got {type(x).__name__} {x!r}"
    try:
        json.loads(x)
    except ValueError as error:
        return f"must be JSON text ({error})"
    return None


def count(required: bool = True) -> Rule:
    """An integer >= 0."""
    return Rule(lambda x: None if isinstance(x, int) and not isinstance(x, bool) and x >= 0
                else f"must be an integer >= 0, got {x!r}", required)  # fmt: skip


def text(required: bool = True) -> Rule:
    """A string."""
    return Rule(lambda x: None if isinstance(x, str) else f"must be a string, got {x!r}", required)


def integers(required: bool = True) -> Rule:
    """A tuple of integers."""
    return Rule(lambda x: None if isinstance(x, tuple) and all(
        isinstance(v, int) and not isinstance(v, bool) for v in x)
        else f"must be a list of integers, got {x!r}", required)  # fmt: skip


def summary(required: bool = True, difference: bool = False) -> Rule:
    """A :class:`~.summary.Summary` (``difference``: of a paired difference, so rates
    lie in [-1, 1])."""
    return Rule(lambda s: summary_problem(s, difference), required)


def summary_problem(s: Any, difference: bool = False) -> str | None:
    """The first problem of summary ``s`` (module docstring), or ``None``."""
    if not isinstance(s, Summary):
        return f"must be a summary of metrics, got {s!r}"
    for name, e in s.metrics:
        low, high = (-1.0, 1.0) if difference else (0.0, 1.0)
        if name not in RATES:
            low, high = -math.inf, math.inf
        for part, x in (("value", e.value), ("ci_low", e.ci_low), ("ci_high", e.ci_high)):
            if x is None or (math.isnan(x) and name not in RATES):
                continue  # no interval, or undefined (e.g. FT when no robot arrived)
            problem = _number(x, low, high)
            if problem:
                return f"{name}.{part} {problem}"
        if e.has_ci and math.isfinite(e.value):
            slack = TOLERANCE * max(1.0, abs(e.value))
            if not e.ci_low - slack <= e.value <= e.ci_high + slack:
                return (
                    f"{name}.value {e.value!r} lies outside its own interval "
                    f"[{e.ci_low!r}, {e.ci_high!r}]"
                )
    return None


def check_values(record: CellRecord, where: str) -> None:
    """:class:`RecordError` (naming ``where`` and the field) if an ``"ok"`` record's
    result fields break their kind's :attr:`~.base.CellRecord.results` rules."""
    if not record.ok:
        return
    for name, rule in type(record).results.items():
        value = getattr(record, name)
        if value is None:
            if rule.required:
                raise RecordError(f"{where}: {name} is null, but the status is 'ok'")
            continue
        problem = rule.check(value)
        if problem:
            raise RecordError(f"{where}: {name} {problem}")


# ----------------------------------------------------------------------- the run files


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def preset_sha256(preset: Preset) -> str:
    """SHA-256 of a preset's settings (``Preset.to_json()``): the config a cell ran with."""
    return hashlib.sha256(json.dumps(preset.to_json(), sort_keys=True).encode()).hexdigest()


def inside(root: Path, relative: str, where: str) -> Path:
    """``root / relative``, refused when it leaves ``root``."""
    path = (root / relative).resolve()
    if not path.is_relative_to(root.resolve()):
        raise RecordError(f"{where}: {relative!r} is outside the bench folder {root}")
    return path


def seal(record: CellRecord, ctx: RunContext) -> CellRecord:
    """``record`` (just finished) with ``sources`` (the SHA-256 of each of its
    :meth:`~.base.CellRecord.source_files` that exists) and ``preset_sha256``."""
    root = ctx.root.resolve()
    sources = tuple(
        (str(p.resolve().relative_to(root)), file_sha256(p))
        for p in record.source_files(ctx)
        if p.is_file()
    )
    return dataclasses.replace(record, sources=sources, preset_sha256=preset_sha256(ctx.preset))


def _agree(recorded: Any, actual: Any) -> bool:
    if isinstance(recorded, Summary):
        values = actual if isinstance(actual, dict) else {}
        return all(
            name not in values or _agree(e.value, values[name]) for name, e in recorded.metrics
        )
    if _is_number(recorded) and _is_number(actual):
        if math.isnan(recorded) or math.isnan(actual):
            return math.isnan(recorded) and math.isnan(actual)
        return math.isclose(recorded, actual, rel_tol=TOLERANCE, abs_tol=1e-12)
    return recorded == actual


def _shown(x: Any) -> str:
    if isinstance(x, Summary):
        return "{" + ", ".join(f"{n}: {e.value!r}" for n, e in x.metrics) + "}"
    return repr(x)


def check_sources(record: CellRecord, path: Path, root: Path, preset: Preset | None = None) -> None:
    """:class:`RecordError` naming ``path`` and the field when the record at ``path``
    (in bench folder ``root``) is not bound to its run (module docstring)."""
    where = str(path)
    expected = Path(root) / "cells" / f"{record.key}.json"
    if path.resolve() != expected.resolve():
        raise RecordError(f"{where}: the record of cell {record.key!r} belongs in {expected}")
    if not record.ok:
        return
    stamp = record.preset_sha256
    if preset is not None and stamp is not None and stamp != preset_sha256(preset):
        raise RecordError(
            f"{where}: preset_sha256 {stamp[:12]}… is not this run's preset "
            f"{preset.name!r} ({preset_sha256(preset)[:12]}…)"
        )
    for relative, sha in record.sources:
        source = inside(Path(root), relative, where)
        if not source.is_file():
            raise RecordError(f"{where}: sources: {relative} is missing")
        if file_sha256(source) != sha:
            raise RecordError(
                f"{where}: sources: {relative} has changed since the record was written "
                "(SHA-256 differs)"
            )
    for name, (actual, source_name) in record.from_sources(Path(root)).items():
        recorded = getattr(record, name)
        if not _agree(recorded, actual):
            shown = _shown(actual) if not isinstance(actual, dict) else _shown_values(actual)
            raise RecordError(
                f"{where}: {name} {_shown(recorded)}, but the run's {source_name} says {shown}"
            )


def _shown_values(values: dict[str, Any]) -> str:
    return "{" + ", ".join(f"{n}: {v!r}" for n, v in values.items()) + "}"


def read_sources(root: Path, files: Iterable[tuple[str, Callable[[Path], dict[str, Any]]]]):
    """``{field: (value, file)}`` from ``(relative file, reader)`` pairs: each reader
    gets the file (skipped when absent) and returns ``{field: value}``; a file that
    cannot be read is a :class:`RecordError` naming it."""
    out: dict[str, tuple[Any, str]] = {}
    for relative, reader in files:
        path = Path(root) / relative
        if not path.is_file():
            continue
        try:
            values = reader(path)
        except (OSError, ValueError, KeyError, TypeError, IndexError) as error:
            raise RecordError(f"{path}: unreadable run file ({error})") from error
        out.update({k: (v, relative) for k, v in values.items()})
    return out


def json_file(path: Path) -> Any:
    """A small JSON run file's content."""
    return json.loads(path.read_text(encoding="utf-8"))


def open_loop_values(path: Path) -> dict[str, float]:
    """The point values of ``bootstrap`` (:mod:`mrpp_env.action_metrics`) of a saved
    predictions file (the values do not depend on the resamples: one is drawn)."""
    return {n: m["value"] for n, m in bootstrap(load_predictions(path), samples=1).items()}


def closed_loop_values(path: Path) -> dict[str, float]:
    """Every :data:`mrpp_env.metrics.METRICS` value of a saved ``episodes.npz``."""
    records = load_episodes(path)
    return {name: float(fn(records)) for name, fn in METRICS.items()}


__all__ = [
    "RATES",
    "TOLERANCE",
    "Rule",
    "check_sources",
    "check_values",
    "closed_loop_values",
    "count",
    "file_sha256",
    "integers",
    "json_file",
    "json_text",
    "number",
    "number_or_nan",
    "open_loop_values",
    "preset_sha256",
    "read_sources",
    "seal",
    "summary",
    "summary_problem",
    "text",
    "unit",
]
