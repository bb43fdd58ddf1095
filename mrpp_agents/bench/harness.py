"""The benchmark harness: data sets → Table I/III training cells → Table II/III
closed-loop evaluation cells → speed cells, resumable, on local processes or Ray.

Layout of ``--out`` (default ``bench/<preset>``)::

    data/<dataset>/          generated data sets (resumable themselves)
    runs/<cell key>/         one behaviour-cloning run directory per training cell
    cells/<cell key>.json    the finished cell's record (status "ok" or "failed")
    results.json             every cell, the preset, environment and versions
    tables.md, *.png         :mod:`mrpp_agents.bench.report`

A cell whose record says "ok" is skipped on the next run (resume); a failed cell (its
exception is recorded with the traceback's last line) is retried on the next run and
never stops the others. Stages run in order because they depend on each other (Table II
evaluates Table I's runs, Table III's closed-loop cells its own ablation runs); the cells within a stage run in parallel: ``backend="local"``
uses ``workers`` spawned processes, ``backend="ray"`` submits each cell as a Ray task
(``ray.init(address=...)``; a local instance when no address is given).
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from mrpp_agents.bench.presets import ABLATION_VARIANTS, PRESETS, Preset

TABLES: tuple[str, ...] = ("table1", "table2", "table3", "speed")
SPEED_SCRIPTS: dict[str, str] = {
    "env": "env_speed.py",
    "data": "data_speed.py",
    "policy": "policy_speed.py",
}


@dataclass(frozen=True)
class Cell:
    """One unit of work; ``key`` names its record file and run directory."""

    key: str
    table: str
    params: dict[str, Any] = field(default_factory=dict)


def plan(preset: Preset, only: Iterable[str] = TABLES) -> list[list[Cell]]:
    """The stages of cells of ``preset`` restricted to the tables in ``only``."""
    only = set(only)
    unknown = sorted(only - set(TABLES))
    if unknown:
        raise ValueError(f"--only must name tables among {TABLES}, got {unknown}")
    need_data = set()
    train_cells: list[Cell] = []
    if "table1" in only or "table2" in only:
        for ds in preset.datasets:
            for model in preset.models:
                for hops in preset.hops if model != "cnn" else preset.hops[:1]:
                    for seed in preset.seeds:
                        train_cells.append(_train_cell("table1", ds, model, hops, seed, None))
                        need_data.add(ds)
    if "table3" in only:
        for variant in preset.ablation_variants:
            for seed in preset.seeds:
                train_cells.append(
                    _train_cell(
                        "table3",
                        preset.ablation_dataset,
                        "geognn",
                        preset.ablation_hops,
                        seed,
                        variant,
                    )
                )
                need_data.add(preset.ablation_dataset)
    stages = [
        [Cell(f"data/{ds}", "data", {"dataset": ds}) for ds in sorted(need_data)],
        train_cells,
    ]
    evals: list[Cell] = []
    if "table2" in only:
        evals += [
            Cell(f"table2/{m}/expert", "table2", {"map_type": m, "model": "expert"})
            for m in preset.eval_map_types
        ]
        for map_type in preset.eval_map_types:
            for model in preset.models:
                hops = preset.table2_hops if model != "cnn" else preset.hops[0]
                evals.append(
                    Cell(
                        f"table2/{map_type}/{model}/h{hops}",
                        "table2",
                        {
                            "map_type": map_type,
                            "model": model,
                            "hops": hops,
                            "dataset": f"{map_type}-random",
                        },
                    )
                )
    if "table3" in only:
        # Table III's FT/SR: each variant in closed loop on the map type of its data set
        map_type = preset.ablation_dataset.split("-", 1)[0]
        for variant in preset.ablation_variants:
            evals.append(
                Cell(
                    f"table3/{map_type}/geognn-{variant}/h{preset.ablation_hops}",
                    "table3",
                    {
                        "map_type": map_type,
                        "model": "geognn",
                        "hops": preset.ablation_hops,
                        "dataset": preset.ablation_dataset,
                        "variant": variant,
                    },
                )
            )
    stages.append(evals)
    if "speed" in only:
        stages.append([Cell(f"speed/{name}", "speed", {"name": name}) for name in SPEED_SCRIPTS])
    return [s for s in stages if s]


def _train_cell(table, dataset, model, hops, seed, variant) -> Cell:
    name = model if variant is None else f"{model}-{variant}"
    return Cell(
        f"{table}/{dataset}/{name}/h{hops}/s{seed}",
        table,
        {"dataset": dataset, "model": model, "hops": hops, "seed": seed, "variant": variant},
    )


def _env_config(preset: Preset):
    import mrpp_env

    return mrpp_env.EnvConfig(n_robots=preset.n_robots, n_obstacles=preset.n_obstacles)


def run_cell(cell: Cell, preset_name: str, out: str) -> dict[str, Any]:
    """Run one cell in this process and return its record (never raises)."""
    preset = PRESETS[preset_name]
    root = Path(out)
    started = time.perf_counter()
    record: dict[str, Any] = {"key": cell.key, "table": cell.table, **cell.params}
    try:
        record.update(_RUNNERS[cell.table](cell, preset, root))
        record["status"], record["error"] = "ok", None
    except Exception as error:  # a failed cell is recorded, the sweep goes on
        record["status"] = "failed"
        record["error"] = f"{type(error).__name__}: {error}"
        record["traceback"] = traceback.format_exc(limit=5)
    record["seconds"] = time.perf_counter() - started
    return record


def _run_data(cell: Cell, preset: Preset, root: Path) -> dict[str, Any]:
    from mrpp_env.datasets import generate_dataset

    summary = generate_dataset(
        cell.params["dataset"],
        preset.snapshots,
        root / "data" / cell.params["dataset"],
        seed=0,
        base_config=_env_config(preset),
        progress=False,
    )
    return {"snapshots": summary.snapshots, "bytes_per_snapshot": summary.bytes_per_snapshot}


def _run_train(cell: Cell, preset: Preset, root: Path) -> dict[str, Any]:
    from mrpp_agents.train import TrainConfig, train

    p = cell.params
    run_dir = root / "runs" / cell.key
    options = dict(ABLATION_VARIANTS[p["variant"]]) if p["variant"] else {}
    config = TrainConfig(
        epochs=preset.epochs,
        iterations=preset.iterations,
        batch_size=preset.batch_size,
        seed=p["seed"],
    )
    result = train(
        p["model"],
        root / "data" / p["dataset"],
        run_dir,
        hops=p["hops"],
        config=config,
        model_options=options,
        resume=(run_dir / "last.pt").exists(),
        progress=False,
    )
    return {
        "test_accuracy": result["test_accuracy"],
        "val_accuracy": result["best_val_accuracy"],
        "parameters": result["parameters"],
        "run_dir": str(run_dir.relative_to(root)),  # relative: the folder can move
    }


def _best_run(
    root: Path, preset: Preset, dataset: str, model: str, hops: int, variant: str | None = None
) -> Path:
    """The training run of (dataset, model, hops) with the best validation accuracy: of
    Table I, or of Table III's ``variant``."""
    best, best_acc = None, -1.0
    table, name = ("table1", model) if variant is None else ("table3", f"{model}-{variant}")
    for seed in preset.seeds:
        path = root / "cells" / f"{table}/{dataset}/{name}/h{hops}/s{seed}.json"
        if path.exists():
            rec = json.loads(path.read_text())
            if rec["status"] == "ok" and rec["val_accuracy"] > best_acc:
                best, best_acc = root / rec["run_dir"], rec["val_accuracy"]
    if best is None:
        raise RuntimeError(f"no finished {table} run for {dataset}/{name}/h{hops}")
    return best


def _run_evaluate(cell: Cell, preset: Preset, root: Path) -> dict[str, Any]:
    from mrpp_agents.evaluate import evaluate

    p = cell.params
    policy = "expert"
    if p["model"] != "expert":
        policy = str(_best_run(root, preset, p["dataset"], p["model"], p["hops"], p.get("variant")))
    result = evaluate(
        policy,
        map_type=p["map_type"],
        maps=preset.eval_maps,
        seed=0,
        safety=True,
        base_config=_env_config(preset),
        progress=False,
    )
    run_dir = policy if policy == "expert" else str(Path(policy).relative_to(root))
    return {"summary": result.summary, "maps": preset.eval_maps, "run_dir": run_dir}


def _run_speed(cell: Cell, preset: Preset, root: Path) -> dict[str, Any]:
    script = Path(__file__).resolve().parents[2] / "benchmarks" / SPEED_SCRIPTS[cell.params["name"]]
    if not script.exists():
        raise FileNotFoundError(f"{script} (speed cells need a source checkout)")
    with tempfile.TemporaryDirectory() as tmp:
        target = Path(tmp) / "speed.json"
        args = list(preset.speed_args.get(cell.params["name"], ()))
        subprocess.run(
            [sys.executable, str(script), *args, "--json", str(target)],
            check=True,
            capture_output=True,
            text=True,
            timeout=3600,
        )
        return {"figures": json.loads(target.read_text())}


def _run_table3(cell: Cell, preset: Preset, root: Path) -> dict[str, Any]:
    """Table III has training cells (per data set) and closed-loop cells (per map type)."""
    runner = _run_evaluate if "map_type" in cell.params else _run_train
    return runner(cell, preset, root)


_RUNNERS: dict[str, Callable[[Cell, Preset, Path], dict[str, Any]]] = {
    "data": _run_data,
    "table1": _run_train,
    "table3": _run_table3,
    "table2": _run_evaluate,
    "speed": _run_speed,
}


def _record_path(root: Path, key: str) -> Path:
    return root / "cells" / f"{key}.json"


def _save_record(root: Path, record: dict[str, Any]) -> None:
    path = _record_path(root, record["key"])
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(record, indent=1, default=str) + "\n")
    os.replace(tmp, path)


def _execute(cells: list[Cell], preset: str, root: Path, backend: str, workers: int, ray_address):
    """Yield the records of ``cells`` as they finish."""
    if backend == "ray":
        import ray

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
                yield {
                    "key": cell.key,
                    "table": cell.table,
                    **cell.params,
                    "status": "failed",
                    "error": f"ray task failed: {error}",
                }
        return
    if backend != "local":
        raise ValueError(f"backend must be 'local' or 'ray', got {backend!r}")
    if workers <= 1 or len(cells) <= 1:
        for cell in cells:
            yield run_cell(cell, preset, str(root))
        return
    import multiprocessing as mp

    threads = max(1, (os.cpu_count() or 1) // workers)
    with mp.get_context("spawn").Pool(
        workers, initializer=_limit_threads, initargs=(threads,)
    ) as pool:
        yield from pool.imap_unordered(_run_cell_star, [(c, preset, str(root)) for c in cells])


def _limit_threads(threads: int) -> None:
    """Give each worker process its share of the cores: by default torch takes them all
    in every process, and oversubscribed OpenMP threads spin (on 2 cores, 2 workers with
    2 threads each spent over 19 CPU-minutes on a Table II cell that needs about 2)."""
    import torch

    torch.set_num_threads(threads)


def _run_cell_star(args) -> dict[str, Any]:
    return run_cell(*args)


def environment(device: str = "cpu") -> dict[str, str]:
    import numpy
    import torch

    import mrpp_env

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


def run_bench(
    preset: str = "smoke",
    only: Iterable[str] = TABLES,
    backend: str = "local",
    ray_address: str | None = None,
    out: str | os.PathLike | None = None,
    workers: int = 1,
    progress: bool = True,
) -> dict[str, Any]:
    """Run (or resume) a preset; returns the ``results.json`` content."""
    from tqdm.auto import tqdm

    from mrpp_agents.bench.report import write_report

    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {sorted(PRESETS)}, got {preset!r}")
    root = Path(out or Path("bench") / preset)
    root.mkdir(parents=True, exist_ok=True)
    stages = plan(PRESETS[preset], only)
    total = sum(len(s) for s in stages)
    bar = tqdm(total=total, desc=f"bench {preset}", unit="cell", disable=not progress)
    records: dict[str, dict[str, Any]] = {}
    for stage in stages:
        todo = []
        for cell in stage:
            path = _record_path(root, cell.key)
            if path.exists() and json.loads(path.read_text()).get("status") == "ok":
                records[cell.key] = json.loads(path.read_text())
                bar.update(1)
            else:
                todo.append(cell)
        for record in _execute(todo, preset, root, backend, workers, ray_address):
            _save_record(root, record)
            records[record["key"]] = record
            bar.update(1)
            if record["status"] != "ok":
                bar.write(f"cell {record['key']} failed: {record['error']}")
    bar.close()
    results = {
        "preset": preset,
        "preset_config": asdict(PRESETS[preset]),
        "seeds": list(PRESETS[preset].seeds),
        "environment": environment(),
        "cells": [records[c.key] for stage in stages for c in stage if c.table != "data"],
        "data": [records[c.key] for stage in stages for c in stage if c.table == "data"],
    }
    (root / "results.json").write_text(json.dumps(results, indent=1, default=str) + "\n")
    write_report(results, root)
    return results
