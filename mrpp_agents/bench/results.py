"""A bench folder's results as one typed object, and its ``results.json``.

``results.json`` (format 2)::

    {"format": 2, "preset": name, "preset_config": Preset.to_json(), "seeds": [...],
     "environment": {...}, "run": {"only": [...], "keys": [...], "failed": [...]},
     "cells": [record.to_json(), ...], "unreadable": ["path: why", ...]}

:meth:`BenchResults.from_json` also reads the format written before records were typed
(no ``"format"``; data set cells in a separate ``"data"`` list; untyped cells, see
:func:`mrpp_agents.bench.records.upgrade_legacy_record`), so an old ``results.json``
(e.g. ``results/quick/results.json``) renders with the current report:
``python -m mrpp_agents.bench.report old/results.json`` or
:func:`convert_results` to rewrite it in the current format.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mrpp_agents.bench.presets import PRESETS, Preset
from mrpp_agents.bench.records import CellRecord, RecordError, read_record, record_from_json
from mrpp_agents.bench.records.base import kinds_in_plan_order

FORMAT = 2
"""The ``results.json`` format this module writes."""


@dataclass(frozen=True)
class BenchResults:
    """Every record of a bench folder with the preset and the environment.

    Attributes:
        preset: the preset of the run (``None`` if the file did not say).
        environment: ``(name, value)`` pairs: versions and hardware.
        records: the cells' records, in plan order (unknown ones last, by key).
        unreadable: ``"where: why"`` for each record that could not be read.
        only, planned: the last run's ``--only`` tables and planned cell keys.
        failed: the cells that failed in the last run (whatever the folder holds now).
        preset_name: the preset's name as recorded (also when ``preset`` is ``None``).
    """

    preset: Preset | None
    environment: tuple[tuple[str, str], ...]
    records: tuple[CellRecord, ...]
    unreadable: tuple[str, ...] = ()
    only: tuple[str, ...] = ()
    planned: tuple[str, ...] = ()
    preset_name: str | None = None
    failed: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.preset_name is None and self.preset is not None:
            object.__setattr__(self, "preset_name", self.preset.name)
        object.__setattr__(self, "records", order_records(self.records, self.preset))

    @property
    def env(self) -> dict[str, str]:
        return dict(self.environment)

    def of_kind(self, kind: type[CellRecord]) -> list[CellRecord]:
        return [r for r in self.records if isinstance(r, kind)]

    def to_json(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "preset": self.preset_name,
            "preset_config": None if self.preset is None else self.preset.to_json(),
            "seeds": None if self.preset is None else list(self.preset.seeds),
            "environment": self.env,
            "run": {
                "only": list(self.only),
                "keys": list(self.planned),
                "failed": list(self.failed),
            },
            "cells": [r.to_json() for r in self.records],
            "unreadable": list(self.unreadable),
        }

    @classmethod
    def from_json(cls, data: Any) -> BenchResults:
        """The results of a ``results.json`` object of either format; cells that cannot
        be read are listed in ``unreadable`` (``RecordError`` if ``data`` is no object)."""
        if not isinstance(data, dict):
            raise RecordError(f"results must be a JSON object, got {type(data).__name__}")
        unreadable = list(data.get("unreadable") or ())
        preset = None
        name = data.get("preset")
        if data.get("preset_config") is not None:
            try:
                preset = Preset.from_json(data["preset_config"])
            except (ValueError, TypeError, KeyError) as error:
                unreadable.append(f"preset_config: {error}")
        cells = list(data.get("cells") or ())
        if data.get("format") is None:
            cells += list(data.get("data") or ())  # legacy: data set cells apart
        records = []
        for i, c in enumerate(cells):
            try:
                records.append(record_from_json(c))
            except (ValueError, TypeError, KeyError) as error:
                key = c.get("key") if isinstance(c, dict) else None
                unreadable.append(f"cells[{i}] {key or ''}: {error}".replace(" :", ":"))
        run = data.get("run") or {}
        return cls(
            preset=preset,
            environment=tuple((str(k), str(v)) for k, v in (data.get("environment") or {}).items()),
            records=tuple(records),
            unreadable=tuple(unreadable),
            only=tuple(run.get("only", ())),
            planned=tuple(run.get("keys", ())),
            preset_name=None if name is None else str(name),
            failed=tuple(run.get("failed", ())),
        )

    @classmethod
    def load(cls, path: str | os.PathLike) -> BenchResults:
        """From a ``results.json`` file."""
        return cls.from_json(json.loads(Path(path).read_text(encoding="utf-8")))


def order_records(records: tuple[CellRecord, ...], preset: Preset | None) -> tuple[CellRecord, ...]:
    """``records`` in ``preset``'s plan order (all its tables; unplanned ones last, by
    kind stage and key); one record per key (the last one given wins)."""
    by_key = {r.key: r for r in records}
    order: dict[str, int] = {}
    if preset is not None:
        for kind in kinds_in_plan_order():
            for cell in kind.plan(preset, frozenset(preset.tables)):
                order.setdefault(cell.key, len(order))
    return tuple(
        sorted(
            by_key.values(), key=lambda r: (r.key not in order, order.get(r.key, 0), r.stage, r.key)
        )
    )


def folder_records(
    root: str | os.PathLike, preset: Preset | None = None
) -> tuple[tuple[CellRecord, ...], tuple[str, ...]]:
    """Every record under ``root/cells`` that proves itself against its run's files
    (:func:`~mrpp_agents.bench.records.read_record` with ``root`` and ``preset``), and
    ``"path: why"`` for each one that does not (unreadable, bad values, disagreeing)."""
    records, unreadable = [], []
    for path in sorted((Path(root) / "cells").rglob("*.json")):
        try:
            records.append(read_record(path, root, preset))
        except RecordError as error:
            unreadable.append(str(error))
    return tuple(records), tuple(unreadable)


def convert_results(path: str | os.PathLike, out: str | os.PathLike | None = None) -> Path:
    """Rewrite a ``results.json`` of any format in the current one (to ``out``, default
    in place); returns the path written. Every number is kept."""
    results = BenchResults.load(path)
    if results.preset is None and results.preset_name in PRESETS:
        results = BenchResults(**{**results.__dict__, "preset": PRESETS[results.preset_name]})
    target = Path(out or path)
    target.write_text(json.dumps(results.to_json(), indent=1) + "\n")
    return target
