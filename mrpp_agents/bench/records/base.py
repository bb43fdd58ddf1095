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
  (:meth:`~CellRecord.to_json`, :func:`~.store.record_from_json`).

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

Inputs: a cell that reads other cells' records (a closed-loop cell the training runs it
evaluates, a comparison both sides' runs) declares their keys
(:meth:`~CellRecord.inputs`, spelled by :mod:`.keys`); the harness reads them
(:func:`~.store.context`) into the :class:`RunContext` the cell runs with
(:meth:`RunContext.input`), so no record module imports another kind to look one up.

Reading records (:mod:`.store`): :func:`~.store.record_from_json`,
:func:`~.store.read_record`; records written before records were typed (no ``"kind"``
key, ``"traceback"`` instead of ``"log_tail"``, raw speed ``"figures"``) are read by
:func:`~.store.upgrade_legacy_record`, so old bench folders resume.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, ClassVar, TypeVar

from mrpp_agents.bench.records.errors import (  # noqa: F401 (re-exported)
    LOG_TAIL_LINES,
    CellError,
    RecordError,
    error_line,
    tail_lines,
    traceback_tail,
)
from mrpp_env._util.validation import check_choice

if TYPE_CHECKING:
    from mrpp_agents.bench.presets import Preset

STATUSES: tuple[str, ...] = ("pending", "ok", "failed")
"""A record's ``status``: not run yet, finished, or failed (with ``error``/``log_tail``)."""

REPORT_SECTIONS: tuple[str, ...] = ("data", "accuracy", "rollout", "compare", "speed")
"""Where the report looks for a kind's cells (:attr:`CellRecord.report_as`)."""

RECORD_KINDS: dict[str, type[CellRecord]] = {}
"""``kind`` → record class; filled by defining a subclass."""

KIND_ORDER: tuple[str, ...] = (
    "train", "rollout", "rule", "compare", "dagger", "data", "encoder", "head", "speed",
    "finetune", "diagnostics", "gap",
)  # fmt: skip
"""The order of the kinds within a stage (the plan's and the report's order); a kind
not listed comes after these."""


def kinds_in_plan_order() -> list[type[CellRecord]]:
    """Every registered kind, by ``stage``, then in :data:`KIND_ORDER`."""
    rank = {k: i for i, k in enumerate(KIND_ORDER)}
    return sorted(RECORD_KINDS.values(), key=lambda k: (k.stage, rank.get(k.kind, len(rank))))


R = TypeVar("R", bound="CellRecord")


@dataclass(frozen=True)
class RunContext:
    """What a running cell sees: the preset, the bench folder ``root`` and the records of
    the cells it declared as inputs (:meth:`CellRecord.inputs`; ``None``: not in the
    folder), read by the harness (:func:`~.store.context`)."""

    preset: Preset
    root: Path
    inputs: Mapping[str, CellRecord | None] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "inputs", MappingProxyType(dict(self.inputs)))

    def record_path(self, key: str) -> Path:
        return self.root / "cells" / f"{key}.json"

    def input(self, key: str) -> CellRecord | None:
        """The record of input ``key`` (``None`` if the folder has none); ``KeyError``
        naming the key when the running cell did not declare it."""
        if key not in self.inputs:
            raise KeyError(f"cell input {key!r} was not declared (declared: {sorted(self.inputs)})")
        return self.inputs[key]

    def finished_input(self, key: str) -> CellRecord | None:
        """The record of input ``key`` if it finished (``"ok"``), else ``None``."""
        record = self.input(key)
        return record if record is not None and record.ok else None


def best_by_validation(records: Iterable[CellRecord | None]) -> CellRecord | None:
    """The finished training-like record (one with ``val_accuracy`` and ``run_dir``) with
    the highest validation accuracy, the first of equals; ``None`` if none finished."""
    best, best_acc = None, -math.inf
    for rec in records:
        acc = getattr(rec, "val_accuracy", None)
        if rec is not None and rec.ok and acc is not None and acc > best_acc:
            best, best_acc = rec, acc
    return best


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

    def inputs(self, preset: Preset) -> tuple[str, ...]:
        """The keys of the cells whose records this cell reads when it runs or seals
        (none by default); the harness hands them over in :attr:`RunContext.inputs`."""
        return ()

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
    _written_when_set: ClassVar[dict[str, Any]] = {}
    """Field name → its default: fields added to a kind after records of it were
    written, left out of :meth:`to_json` at that default (so those records, and the
    ``results.json`` of the runs that wrote them, read and write as before)."""

    def to_json(self) -> dict[str, Any]:
        """``{"kind", "key", <every field>}``, JSON-ready."""
        out: dict[str, Any] = {"kind": self.kind, "key": self.key}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name in self._written_when_set and value == self._written_when_set[f.name]:
                continue
            out[f.name] = _encode(value)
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
