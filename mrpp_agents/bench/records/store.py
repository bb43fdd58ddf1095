"""Reading cell records: from their JSON (:func:`record_from_json`, either format), from
a bench folder (:func:`read_record`, checked against the run's files), and the inputs a
cell declares (:func:`context`: the :class:`~.base.RunContext` the harness runs it
with).

Records written before records were typed (no ``"kind"`` key, ``"traceback"`` instead
of ``"log_tail"``, raw speed ``"figures"``) are read by :func:`upgrade_legacy_record`,
so old bench folders resume.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mrpp_agents.bench.records.base import RECORD_KINDS, CellRecord, RunContext
from mrpp_agents.bench.records.checks import check_sources, check_values
from mrpp_agents.bench.records.errors import RecordError, error_line, tail_lines
from mrpp_agents.bench.speed import figures_from_details

if TYPE_CHECKING:
    from mrpp_agents.bench.presets import Preset

RECORD_LIMIT = 64 << 20
"""A cell record file larger than this many bytes is refused unread."""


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


def context(cell: CellRecord, preset: Preset, root: str | Path) -> RunContext:
    """The :class:`~.base.RunContext` of ``cell`` in bench folder ``root``: every input
    it declares (:meth:`~.base.CellRecord.inputs`) read from ``root/cells`` and checked
    against its run (:func:`read_record`), ``None`` where the folder has no record;
    :class:`RecordError` when one is there but does not prove itself."""
    root = Path(root)
    inputs: dict[str, CellRecord | None] = {}
    for key in cell.inputs(preset):
        path = root / "cells" / f"{key}.json"
        inputs[key] = read_record(path, root, preset) if path.is_file() else None
    return RunContext(preset, root, inputs)


__all__ = ["RECORD_LIMIT", "context", "read_record", "record_from_json", "upgrade_legacy_record"]
