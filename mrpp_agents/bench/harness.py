"""The benchmark harness: data sets → Table I/III training cells (and the experiments'
DAgger and PPO fine-tuning runs) → closed-loop evaluation cells → comparison and speed
cells, resumable, on local processes or Ray.

Layout of ``--out`` (default ``bench/<preset>``)::

    data/<dataset>/          generated data sets (resumable themselves)
    runs/<cell key>/         one behaviour-cloning run directory per training cell
    cells/<cell key>.json    the cell's typed record (:mod:`mrpp_agents.bench.records`)
    results.json             every record in the folder, the preset, environment, versions
    tables.md, *.png         :mod:`mrpp_agents.bench.report`

One writer per folder: a run holds ``OUT/.lock`` (:mod:`.lock`), and a second run on
the same ``--out`` fails up front, naming the holder.

A cell whose record says "ok" is skipped on the next run (resume) — provided the record
proves itself (:mod:`mrpp_agents.bench.records.checks`: its values have their kind's
types and ranges, and agree with its run's files); one that does not is rerun. A failed
cell (its
error, and the last lines of its traceback or command output, are recorded) is retried
on the next run and never stops the others. Stages run in order because they depend on
each other (Table II evaluates Table I's runs, Table III's closed-loop cells its own
ablation runs); the cells within a stage run in parallel: ``backend="local"`` uses
``workers`` spawned processes, ``backend="ray"`` submits each cell as a Ray task
(``ray.init(address=...)``; a local instance when no address is given).

A cell that reads other cells' records declares their keys
(:meth:`~mrpp_agents.bench.records.CellRecord.inputs`); :func:`run_cell` reads them from
the folder (each proving itself like a resumed record) and hands them to the cell, so no
cell looks another up by itself. ``preset`` is a built-in preset's name or a
:class:`~.presets.Preset` (``benchmarks/finetune_gain.py`` and ``dagger_gain.py`` build
theirs from their flags); its ``tables`` bound what ``only`` may run.

``results.json`` and the report are built from **every** record in ``cells/``, not only
from the cells of this run: ``--only table1`` into a folder that already holds Table II
cells keeps them. A folder belongs to one preset: running another preset into it raises
``ValueError`` (its finished cells would be reused with the wrong budget).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import platform
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy
import torch
from tqdm.auto import tqdm

import mrpp_env
from mrpp_agents.bench.lock import bench_lock
from mrpp_agents.bench.presets import PRESETS, TABLES, Preset
from mrpp_agents.bench.records import CellRecord, RecordError, read_record
from mrpp_agents.bench.records.base import kinds_in_plan_order
from mrpp_agents.bench.records.checks import seal
from mrpp_agents.bench.records.errors import error_line, tail_lines, traceback_tail
from mrpp_agents.bench.records.store import context
from mrpp_agents.bench.report import write_report
from mrpp_agents.bench.results import BenchResults, folder_records
from mrpp_env.processes import end_with_parent

__all__ = ["TABLES", "environment", "plan", "run_bench", "run_cell"]


def plan(preset: Preset, only: Iterable[str] = TABLES) -> list[list[CellRecord]]:
    """The stages of pending cells of ``preset`` restricted to the tables in ``only``
    (among the preset's :attr:`~.presets.Preset.tables`): every registered record kind's
    :meth:`~CellRecord.plan`, grouped by its ``stage``.

    Raises:
        ValueError: ``only`` names an unknown table, or none of the preset's tables.
    """
    only = frozenset(only)
    unknown = sorted(only - set(TABLES))
    if unknown:
        raise ValueError(f"--only must name tables among {TABLES}, got {unknown}")
    if not only & set(preset.tables):
        raise ValueError(
            f"--only {','.join(sorted(only))}: preset {preset.name!r} runs none of these "
            f"(its tables: {','.join(preset.tables)})"
        )
    only = only & frozenset(preset.tables)
    stages: dict[int, list[CellRecord]] = {}
    for kind in kinds_in_plan_order():
        cells = kind.plan(preset, only)
        if cells:
            stages.setdefault(kind.stage, []).extend(cells)
    return [stages[s] for s in sorted(stages)]


def run_cell(cell: CellRecord, preset: Preset | str, out: str) -> CellRecord:
    """Run one cell in this process and return its record (never raises): its declared
    inputs are read from ``out`` first (:func:`~.records.store.context`), and a finished
    record is sealed with its run files' SHA-256 (:func:`~.records.checks.seal`).
    ``preset``: a :class:`Preset` or the name of a built-in one."""
    preset = PRESETS[preset] if isinstance(preset, str) else preset
    started = time.perf_counter()
    try:
        ctx = context(cell, preset, out)
        record = seal(cell.run(ctx), ctx)
    except Exception as error:  # a failed cell is recorded, the sweep goes on
        tail = getattr(error, "log_tail", None) or traceback_tail(error)
        record = cell.failure(error_line(error), tail)
    return record.finished_in(time.perf_counter() - started)


def _save_record(root: Path, record: CellRecord) -> None:
    path = root / "cells" / f"{record.key}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(record.to_json(), indent=1) + "\n")
    os.replace(tmp, path)


def _execute(
    cells: list[CellRecord],
    preset: Preset,
    root: Path,
    backend: str,
    workers: int,
    ray_address: str | None,
) -> Iterator[CellRecord]:
    """Yield the records of ``cells`` as they finish."""
    if backend == "ray":
        import ray  # lazy: an optional dependency (the ``ray`` extra)

        if not ray.is_initialized():
            ray.init(address=ray_address, include_dashboard=False, log_to_driver=False)
        task = ray.remote(run_cell)
        pending = {task.remote(c, preset, str(root)): c for c in cells}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            cell = pending.pop(done[0])
            try:
                yield ray.get(done[0])
            except Exception as error:  # the worker itself died
                yield cell.failure(f"ray task failed: {error_line(error)}", tail_lines(str(error)))
        return
    if workers <= 1 or len(cells) <= 1:
        for cell in cells:
            yield run_cell(cell, preset, str(root))
        return
    threads = max(1, (os.cpu_count() or 1) // workers)
    with mp.get_context("spawn").Pool(
        workers, initializer=_init_worker, initargs=(os.getpid(), threads)
    ) as pool:
        yield from pool.imap_unordered(_run_cell_star, [(c, preset, str(root)) for c in cells])


def _init_worker(parent: int, threads: int) -> None:
    """Pool initializer: end with the parent process (a killed ``mrpp bench`` leaves no
    worker running beside its rerun), then :func:`_limit_threads`."""
    end_with_parent(parent)
    _limit_threads(threads)


def _limit_threads(threads: int) -> None:
    """Give each worker process its share of the cores: by default torch takes them all
    in every process, and oversubscribed OpenMP threads spin (on 2 cores, 2 workers with
    2 threads each spent over 19 CPU-minutes on a Table II cell that needs about 2)."""
    torch.set_num_threads(threads)


def _run_cell_star(args: tuple[CellRecord, Preset, str]) -> CellRecord:
    return run_cell(*args)


def environment(device: str = "cpu") -> dict[str, str]:
    """Versions and hardware of this process (``results.json``'s ``environment``)."""
    return {
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": numpy.__version__,
        "mrpp_geognn": mrpp_env.__version__,
        "platform": platform.platform(),
        "cpu": platform.processor() or platform.machine(),
        "cpus": str(os.cpu_count()),
        "device": device,
    }


def _check_folder(root: Path, preset: str) -> None:
    """``ValueError`` if ``root`` holds the results of another preset."""
    path = root / "results.json"
    if not path.is_file():
        return
    try:
        previous = json.loads(path.read_text(encoding="utf-8")).get("preset")
    except (OSError, ValueError, AttributeError):
        return  # an unreadable results.json is rewritten below
    if previous is not None and previous != preset:
        raise ValueError(
            f"--out {root} holds a bench run of preset {previous!r}, not {preset!r}: "
            "its finished cells would be reused with another budget; choose another --out"
        )


def run_bench(
    preset: str | Preset = "smoke",
    only: Iterable[str] = TABLES,
    backend: str = "local",
    ray_address: str | None = None,
    out: str | os.PathLike | None = None,
    workers: int = 1,
    progress: bool = True,
) -> dict[str, Any]:
    """Run (or resume) a preset (a built-in one's name, or a :class:`Preset`: the
    experiment scripts build theirs from their flags); returns the ``results.json``
    content.

    The returned dict (and ``results.json``) holds every record found in ``out/cells``
    (``"cells"``: each a record's JSON with ``"key"`` and ``"status"``), not only this
    run's; ``"run"`` lists this run's ``only`` and planned ``keys``. A cell's status is
    ``"failed"`` only when it could not run: a missed speed target is ``"ok"`` with
    ``"target_met": false``; ``"run"["failed"]`` lists the cells that failed in this run
    (even if another record of the same key is in the folder now).

    Raises:
        BenchLockedError: another run holds ``out`` (:mod:`mrpp_agents.bench.lock`).
        ValueError: ``out`` holds another preset's run; a bad preset or backend.
    """
    if isinstance(preset, str) and preset not in PRESETS:
        raise ValueError(f"preset must be one of {sorted(PRESETS)}, got {preset!r}")
    if not isinstance(preset, (str, Preset)):
        raise ValueError(f"preset must be a preset name or a Preset, got {preset!r}")
    if backend not in ("local", "ray"):
        raise ValueError(f"backend must be 'local' or 'ray', got {backend!r}")
    preset = PRESETS[preset] if isinstance(preset, str) else preset
    only = tuple(only)
    stages = plan(preset, only)
    root = Path(out or Path("bench") / preset.name)
    with bench_lock(root):
        return _run_locked(preset, stages, only, root, backend, workers, ray_address,
                           progress)  # fmt: skip


def _run_locked(
    preset: Preset,
    stages: list[list[CellRecord]],
    only: tuple[str, ...],
    root: Path,
    backend: str,
    workers: int,
    ray_address: str | None,
    progress: bool,
) -> dict[str, Any]:
    """:func:`run_bench` once ``root``'s lock is held."""
    _check_folder(root, preset.name)
    total = sum(len(s) for s in stages)
    bar = tqdm(total=total, desc=f"bench {preset.name}", unit="cell", disable=not progress)
    failed = []
    for stage in stages:
        todo = []
        for cell in stage:
            path = root / "cells" / f"{cell.key}.json"
            try:
                done = path.is_file() and read_record(path, root, preset).ok
            except RecordError as error:
                bar.write(f"cell {cell.key}: rerun, {error}")
                done = False
            if done:
                bar.update(1)
            else:
                todo.append(cell)
        for record in _execute(todo, preset, root, backend, workers, ray_address):
            _save_record(root, record)
            bar.update(1)
            if record.failed:
                failed.append(record.key)
                bar.write(f"cell {record.key} failed: {record.error}")
    bar.close()
    records, unreadable = folder_records(root, preset)
    results = BenchResults(
        preset=preset,
        environment=tuple(environment().items()),
        records=records,
        unreadable=unreadable,
        only=only,
        planned=tuple(c.key for s in stages for c in s),
        failed=tuple(failed),
    )
    payload = results.to_json()
    (root / "results.json").write_text(json.dumps(payload, indent=1) + "\n")
    write_report(results, root)
    return payload
