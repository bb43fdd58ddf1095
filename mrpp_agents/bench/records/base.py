"""The base of the bench harness's typed cell records.

A *cell* is one unit of work of a bench run. Each cell kind is one frozen dataclass
(subclass of :class:`CellRecord`) that owns, in one place:

* its fields — those that identify the cell (data set, model, hops, seed, …) and, once
  it ran, its results (all immutable: tuples and frozen objects, never dicts or lists);
* its :attr:`~CellRecord.key`, which names its record file ``cells/<key>.json`` and its
  run directory ``runs/<key>``;
* :meth:`~CellRecord.plan`, the cells of this kind a preset asks for, and
  :meth:`~CellRecord.run`, how to run one;
* where the report shows it (:attr:`~CellRecord.report_as`) and its JSON round trip
  (:meth:`~CellRecord.to_json`, :func:`record_from_json`).

Defining a subclass with a ``kind`` registers it in :data:`RECORD_KINDS` (import its
module in :mod:`mrpp_agents.bench.records`): adding a kind of cell is one new class, plus
a renderer in :mod:`mrpp_agents.bench.report.markdown` only if it needs a new table. A
kind that adds rows to an existing table gives its records the attributes that table's
section reads: ``accuracy`` sections read ``dataset``, ``row``, ``column``, ``seed``,
``test_accuracy`` and ``val_accuracy`` (e.g. a rule baseline's accuracy in Table I);
``rollout`` sections read ``map_type``, ``row``, ``column``, ``metric(name)`` and
``maps`` (e.g. a rule policy or an edge-drop variant in closed loop). A subclass of an
existing kind (e.g. DAgger runs as a ``TrainRecord`` subclass) must override
:meth:`~CellRecord.plan`, or it would plan its parent's cells again.

Status: a planned cell is ``"pending"``; a run cell is ``"ok"`` or ``"failed"`` (its
``error`` is the exception's last line, ``log_tail`` the last lines of the command's
output or of the traceback). A speed target that was missed is *not* a failure.

Provenance (:mod:`.checks`): a finished record holds ``sources`` (the SHA-256 of each
run file it summarises, relative to the bench folder) and ``preset_sha256`` (the preset
it ran with); every record read is checked against its kind's :attr:`~CellRecord.results`
rules, and one read from a bench folder against its run's files
(:meth:`~CellRecord.from_sources`), so a record that disagrees with them is refused.

Records written before records were typed (no ``"kind"`` key, ``"traceback"`` instead
of ``"log_tail"``, raw speed ``"figures"``) are read by :func:`upgrade_legacy_record`,
so old bench folders resume.
"""

from __future__ import annotations

import dataclasses
import json
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, TypeVar

from mrpp_env._util.validation import check_choice

if TYPE_CHECKING:
    from mrpp_agents.bench.presets import Preset

STATUSES: tuple[str, ...] = ("pending", "ok", "failed")
"""A record's ``status``: not run yet, finished, or failed (with ``error``/``log_tail``)."""

LOG_TAIL_LINES = 25
"""At most this many output / traceback lines are kept in a record's ``log_tail``."""

REPORT_SECTIONS: tuple[str, ...] = ("data", "accuracy", "rollout", "compare", "speed")
"""Where the report looks for a kind's cells (:attr:`CellRecord.report_as`)."""

RECORD_KINDS: dict[str, type[CellRecord]] = {}
"""``kind`` → record class; filled by defining a subclass."""

RECORD_LIMIT = 64 << 20
"""A cell record file larger than this many bytes is refused unread."""

R = TypeVar("R", bound="CellRecord")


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


@dataclass(frozen=True)
class RunContext:
    """What a running cell sees: the preset and the bench folder ``root``."""

    preset: Preset
    root: Path

    def record_path(self, key: str) -> Path:
        return self.root / "cells" / f"{key}.json"

    def load(self, key: str) -> CellRecord | None:
        """The record of ``key`` in the folder, ``None`` if absent (checked against its
        run's files, :func:`read_record`)."""
        path = self.record_path(key)
        return read_record(path, self.root, self.preset) if path.is_file() else None


@dataclass(frozen=True, kw_only=True)
class CellRecord:
    """One cell of a bench run: what to run and, once run, its outcome (module docstring).

    Attributes:
        table: the paper's table it feeds (``"table1"`` …) or ``"data"`` / ``"speed"``.
        status: one of :data:`STATUSES`.
        error: ``"Type: message"`` of a failure (``None`` otherwise).
        log_tail: the last lines of a failed cell's traceback or command output, or of a
            subprocess cell's output when it succeeded.
        seconds: wall time of the run.
        preset_sha256: SHA-256 of the preset's settings the cell ran with.
        sources: ``(path relative to the bench folder, SHA-256)`` of each run file the
            record summarises (:meth:`source_files`), filled when it finished.
    """

    kind: ClassVar[str] = ""
    stage: ClassVar[int] = 0
    """Cells run in stages, lowest first (later stages read earlier results)."""
    report_as: ClassVar[str] = ""
    """One of :data:`REPORT_SECTIONS`: which report sections read this kind."""
    results: ClassVar[dict[str, Any]] = {}
    """Result field → :class:`~.checks.Rule`: what an ``"ok"`` record's field holds."""

    table: str
    status: str = "pending"
    error: str | None = None
    log_tail: tuple[str, ...] = ()
    seconds: float | None = None
    preset_sha256: str | None = None
    sources: tuple[tuple[str, str], ...] = ()

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if cls.kind:
            if cls.kind in RECORD_KINDS and RECORD_KINDS[cls.kind].__name__ != cls.__name__:
                raise TypeError(f"record kind {cls.kind!r} is defined twice")
            check_choice(cls.__name__, "report_as", cls.report_as, REPORT_SECTIONS)
            RECORD_KINDS[cls.kind] = cls

    def __post_init__(self) -> None:
        check_choice(type(self).__name__, "status", self.status, STATUSES)
        object.__setattr__(self, "log_tail", tuple(str(x) for x in self.log_tail))

    # ------------------------------------------------------------------ identity

    @property
    def key(self) -> str:
        """``cells/<key>.json`` and ``runs/<key>`` name this cell."""
        raise NotImplementedError

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def failed(self) -> bool:
        return self.status == "failed"

    # ------------------------------------------------------------------ running

    @classmethod
    def plan(cls: type[R], preset: Preset, only: frozenset[str]) -> list[R]:
        """The pending cells of this kind that ``preset`` asks for, restricted to the
        tables in ``only`` (in the order they should run and be listed)."""
        raise NotImplementedError

    def run(self: R, ctx: RunContext) -> R:
        """Run this cell; returns its ``"ok"`` record (via :meth:`finished`) or raises."""
        raise NotImplementedError

    def source_files(self, ctx: RunContext) -> list[Path]:
        """The run files this (finished) record summarises (none by default)."""
        return []

    def from_sources(self, root: Path) -> dict[str, tuple[Any, str]]:
        """``{field: (value, file)}``: this record's numbers as its run files under
        ``root`` say them (:func:`~.checks.read_sources`; files that are absent give
        nothing). A summary field's value is ``{metric: value}``."""
        return {}

    def finished(self: R, **results: Any) -> R:
        """This cell with status ``"ok"`` and ``results`` (result fields)."""
        return dataclasses.replace(self, status="ok", error=None, **results)

    def finished_in(self: R, seconds: float) -> R:
        """This record with its run time ``seconds``."""
        return dataclasses.replace(self, seconds=float(seconds))

    def failure(self: R, error: str, log_tail: Iterable[str] = ()) -> R:
        """This cell with status ``"failed"``, ``error`` and ``log_tail``."""
        return dataclasses.replace(self, status="failed", error=error, log_tail=tuple(log_tail))

    # ------------------------------------------------------------------ JSON

    _decoders: ClassVar[dict[str, Callable[[Any], Any]]] = {}
    """Field name → function turning its JSON value into the field's value (tuples of
    strings need none: every list becomes a tuple)."""

    def to_json(self) -> dict[str, Any]:
        """``{"kind", "key", <every field>}``, JSON-ready."""
        out: dict[str, Any] = {"kind": self.kind, "key": self.key}
        for f in dataclasses.fields(self):
            out[f.name] = _encode(getattr(self, f.name))
        return out

    @classmethod
    def _from_fields(cls: type[R], data: dict[str, Any]) -> R:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names - {"kind", "key"})
        if unknown:
            raise RecordError(f"{cls.__name__} record has unknown field(s) {unknown}")
        kwargs = {}
        for name in names & set(data):
            value = data[name]
            decode = _decode_sources if name == "sources" else cls._decoders.get(name)
            if decode is not None and value is not None:
                value = decode(value)
            elif isinstance(value, list):
                value = tuple(value)
            kwargs[name] = value
        try:
            return cls(**kwargs)
        except TypeError as error:  # a missing identifying field
            raise RecordError(f"{cls.__name__} record: {error}") from error


def _decode_sources(value: Any) -> tuple[tuple[str, str], ...]:
    if not isinstance(value, list) or not all(
        isinstance(p, list) and len(p) == 2 and all(isinstance(x, str) for x in p) for p in value
    ):
        raise RecordError(f"sources must be a list of [path, sha256] pairs, got {value!r}")
    return tuple((p, h) for p, h in value)


def _encode(value: Any) -> Any:
    if hasattr(value, "to_json"):
        return value.to_json()
    if isinstance(value, tuple):
        return [_encode(v) for v in value]
    return value


def record_from_json(data: Any) -> CellRecord:
    """The record of a ``cells/<key>.json`` (or ``results.json`` cell) object, of either
    format; raises :class:`RecordError` naming what is wrong."""
    if not isinstance(data, dict):
        raise RecordError(f"a cell record must be a JSON object, got {type(data).__name__}")
    if "kind" not in data:
        data = upgrade_legacy_record(data)
    kind = data["kind"]
    if kind not in RECORD_KINDS:
        raise RecordError(f"record kind must be one of {sorted(RECORD_KINDS)}, got {kind!r}")
    from mrpp_agents.bench.records.checks import check_values

    record = RECORD_KINDS[kind]._from_fields(data)
    if "key" in data and data["key"] != record.key:
        raise RecordError(f"record key {data['key']!r} does not match its fields ({record.key!r})")
    check_values(record, f"record {record.key!r}")
    return record


def upgrade_legacy_record(data: dict[str, Any]) -> dict[str, Any]:
    """A record of the untyped format (before ``"kind"``) in the typed JSON format.

    The kind follows from ``table`` (``table3`` cells with a ``map_type`` are closed-loop
    cells); ``traceback`` becomes ``log_tail``; a speed cell's raw ``figures`` (the
    benchmark script's JSON) become ``details`` and its headline ``figures``.
    """
    d = dict(data)
    table = d.get("table")
    tb = d.pop("traceback", None)
    if tb and not d.get("log_tail"):
        d["log_tail"] = list(tail_lines(tb))
    if table == "speed":
        raw = d.pop("figures", None)
        if raw is not None:
            from mrpp_agents.bench.speed import figures_from_details

            d["details"] = raw
            d["figures"] = [f.to_json() for f in figures_from_details(d["name"], raw)]
        d["kind"] = "speed"
    elif table in ("data", "table1", "table2", "table3"):
        rollout = table == "table2" or (table == "table3" and "map_type" in d)
        d["kind"] = "data" if table == "data" else ("rollout" if rollout else "train")
    else:
        raise RecordError(f"legacy record {d.get('key')!r} has unknown table {table!r}")
    return d


def read_record(
    path: str | Path, root: str | Path | None = None, preset: Preset | None = None
) -> CellRecord:
    """The record stored at ``path`` (:class:`RecordError` naming the file if unreadable
    or if its values break its kind's rules). With ``root`` (the bench folder holding it)
    it must also be bound to its run there (:func:`~.checks.check_sources`; ``preset``:
    the running preset, whose hash the record must carry)."""
    from mrpp_agents.bench.records.checks import check_sources

    path = Path(path)
    try:
        if path.stat().st_size > RECORD_LIMIT:
            raise RecordError(f"{path.stat().st_size} bytes, over {RECORD_LIMIT}")
        record = record_from_json(json.loads(path.read_text(encoding="utf-8")))
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise RecordError(f"{path}: unreadable cell record ({error_line(error)})") from error
    if root is not None:
        check_sources(record, path, Path(root), preset)
    return record
