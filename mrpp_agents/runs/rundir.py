"""One run-directory lifecycle for every trainer: BC, RL fine-tuning, later DAgger.

A :class:`RunDir` is where one training run lives (the file table:
:mod:`mrpp_agents.runs.checkpoint`). Its lifecycle, the same for
:func:`mrpp_agents.bc.train.train` and :func:`mrpp_agents.rl.finetune`:

1. **Start** (:meth:`RunDir.start`) — refuse a directory that already holds a run
   (``config.json``); save the initial ``last.pt`` (with its checksum), then write
   ``config.json`` last: a directory with a run config is always resumable, and a
   start that fails before it leaves no run.
2. **Checkpoints** (:meth:`RunDir.save` / :meth:`RunDir.load`) — atomic writes, a
   SHA-256 in ``checksums.json`` for each, verified before every load, which reads
   tensors only (:func:`mrpp_agents.runs.checkpoint.load_safely`).
2b. **Commits** (:meth:`RunDir.commit`) — how a trainer records a step, epoch or
   round so that a kill at any point leaves the folder describing the checkpoint it
   holds (below).
3. **Resume** (:meth:`RunDir.check_resumable`, :func:`resume_settings`,
   :meth:`RunDir.record_resume`) — the stored settings are the run's; a resume may
   change only the settings the trainer can honour (its ``honoured`` table, documented
   per setting), anything else raises :class:`ResumeError` naming the setting, the
   stored and the given value. Every resume is appended to ``config.json``'s
   ``"resumes"`` (where it resumed and what it changed), and ``"training"`` always
   holds the settings the run continues with.

Atomic run folders: the invariant and the write order
    Every file of a run is written to a temporary name and renamed
    (:func:`~mrpp_agents.runs.checkpoint.save_checkpoint`,
    :func:`~mrpp_agents.runs.checkpoint.write_text_atomic`, :func:`write_log`), so each file
    is always a whole old or a whole new version. ``last.pt`` is the **state of
    record**: besides the resume state it holds ``"views"``, everything the other
    files must say at its point (the *point*: the step, epoch or round of ``last.pt``):

    * ``"best"``: the ``best.pt`` state dict when this point is a new best, else
      ``None`` (``best.pt`` is then the one written by an earlier commit);
    * ``"logs"``: per CSV log (``eval.csv``, ``episodes.csv``, ``metrics.csv``,
      ``rounds.csv``) an update ``{"columns", "point", "after", "rows"}``: the log is
      its rows whose ``point`` column is ``<= after`` (the previous commit's point;
      ``None``: none), then ``rows`` (:func:`log_update`);
    * ``"json"``: whole JSON files (``progress.json``, a curve file).

    :meth:`RunDir.commit` writes, in this order:

    1. ``last.pt`` with its views (pending checksum, rename, checksum) — the commit;
    2. the logs, each rewritten whole (:func:`write_log`);
    3. ``best.pt`` when the views hold one;
    4. the JSON files; ``progress.json`` gets ``"best_sha256"``, the SHA-256 of the
       ``best.pt`` then on disk.

    Every step is idempotent, and a resume repeats 2–4 from ``last.pt``
    (:meth:`RunDir.restore_views`) before it continues: logs are cut back to the
    resume point (rows of a discarded segment dropped) and rows written by the commit
    but lost to the kill restored; a ``best.pt`` and ``progress.json`` cut off from
    their commit rewritten. So whenever the process dies:

    * every log's last row is at or before ``last.pt``'s point, and after the resume
      each log holds exactly the rows of an uninterrupted run from that ``last.pt``;
    * ``progress.json`` and ``best.pt`` agree — except between steps 3 and 4, where
      ``best.pt`` is newer than its record: then ``progress.json``'s
      ``"best_sha256"`` names another file (or is ``null``: the run's first
      ``best.pt``, after a ``progress.json`` written when there was none, as
      DAgger's start writes one) and every load of ``best.pt``
      (:func:`~mrpp_agents.runs.checkpoint.load_checkpoint`, hence ``load_network``,
      ``load_policy``, ``mrpp evaluate``) refuses it with a
      :class:`~mrpp_agents.runs.checkpoint.CheckpointError` naming both files, until a
      resume rewrites the record. A checkpoint its records do not describe is never
      loaded;
    * ``checksums.json`` lists the digest of every ``.pt`` on disk (pending or
      recorded).

    Exempt: ``tensorboard/`` (event files are appended by TensorBoard's writer; a
    resumed run may repeat the curve points of a discarded segment — ``metrics.csv``
    and the other CSV logs hold the same numbers, truncated), ``config.json``'s
    ``"resumes"`` (a record of every resume, including interrupted ones), and data
    folders written by DAgger's collection (checked shard by shard on reuse:
    :mod:`mrpp_agents.dagger.collect`).

How a caller says "not given"
    ``given=None``: use the stored settings. A mapping ``{"epochs": 200}``: change
    only those fields (what a command line should pass: the flags the user typed). A
    full config object: compared field by field with the stored one (what a harness
    that rebuilds its config passes).

:func:`deterministic` is the determinism switch of every trainer:
``torch.use_deterministic_algorithms`` on for CPU runs, restored afterwards.

``python -m mrpp_agents.runs.rundir DIR...`` records the checksums of run directories
written before checksums existed (:func:`mrpp_agents.runs.checkpoint.record_checksums`;
only for files you trust). The shipped pretrained runs were given theirs this way.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import os
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

import torch

from mrpp_agents.runs.checkpoint import (
    BEST_FILE,
    BEST_SHA256_KEY,
    CHECKPOINT_FORMAT,
    CHECKSUM_FILE,
    CONFIG_FILE,
    LAST_FILE,
    PROGRESS_FILE,
    CheckpointError,
    load_checkpoint,
    read_json,
    read_run_config,
    record_checksums,
    save_checkpoint,
    sha256_file,
    write_json_atomic,
    write_text_atomic,
)
from mrpp_agents.runs.untrusted import LOG_MAX_BYTES, read_bounded

LEGACY_RESUME_FILES: dict[str, str] = {
    "ppo_last.zip": (
        "a stable-baselines3 archive written by an older version of this package; such "
        "archives hold pickled objects that run code when loaded, so it is never read"
    ),
}
"""Resume files of older versions that are refused (name → why)."""

Config = TypeVar("Config")

VIEWS_KEY = "views"
"""The entry of ``last.pt`` that holds what the other files say (module docstring)."""


def _plain(value: Any) -> Any:
    """``value`` with numpy scalars as Python numbers and tuples as lists (what
    ``last.pt``'s tensors-only loader reads back)."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if type(value).__module__ == "numpy" and hasattr(value, "item"):
        return value.item()
    return value


# --------------------------------------------------------------------------- CSV logs
def log_update(
    columns: Sequence[str],
    point: str,
    rows: Sequence[Mapping[str, Any]],
    after: float | None = None,
) -> dict[str, Any]:
    """A log's entry in a commit's views: the log becomes its rows whose ``point``
    column is ``<= after`` (``None``: no rows), then ``rows`` (dicts over ``columns``;
    plain values only, they are stored in ``last.pt``)."""
    if point not in columns:
        raise ValueError(f"point column {point!r} is not one of the columns {list(columns)}")
    return {
        "columns": list(columns),
        "point": point,
        "after": after,
        "rows": [dict(row) for row in rows],
    }


def remove_stale_temporaries(folder: str | os.PathLike) -> list[str]:
    """Delete the temporary files (``.NAME.tmp-PID``, :func:`~mrpp_agents.runs.checkpoint.save_atomic`
    and its siblings) that a killed writer left in ``folder``; a file whose process is
    still alive is kept (it may be mid-write). Returns the names removed."""
    removed = []
    for path in Path(folder).glob(".*.tmp-*"):
        pid = path.name.rsplit(".tmp-", 1)[1]
        if not pid.isdigit() or _alive(int(pid)) or not path.is_file():
            continue
        path.unlink(missing_ok=True)
        removed.append(path.name)
    return sorted(removed)


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def _kept_rows(path: Path, columns: list[str], point: str, after: float | None) -> list[list[str]]:
    """The rows of the CSV ``path`` up to the first whose ``point`` exceeds ``after``
    (read as untrusted: a regular file of at most :data:`LOG_MAX_BYTES`)."""
    if after is None or not os.path.lexists(path):
        return []
    text = read_bounded(path, LOG_MAX_BYTES, "run log").decode()
    table = list(csv.reader(io.StringIO(text)))
    if not table:
        return []
    if table[0] != columns:
        raise CheckpointError(
            f"{path}: columns {table[0]} are not this log's {columns}; it was not rewritten"
        )
    index, kept = columns.index(point), []
    for row in table[1:]:
        try:
            if len(row) != len(columns) or float(row[index]) > after:
                break
        except ValueError:  # a torn row of a writer that appended in place
            break
        kept.append(row)
    return kept


def write_log(path: str | os.PathLike, update: Mapping[str, Any]) -> None:
    """Apply a :func:`log_update` to the CSV ``path``, atomically (the whole file is
    rewritten to a temporary name and renamed). Idempotent: applying it again gives
    the same file, which is what a resume does.

    Raises:
        CheckpointError: ``path`` has other columns than the update's.
    """
    path = Path(path)
    columns = list(update["columns"])
    out = io.StringIO()
    writer = csv.writer(out)
    writer.writerow(columns)
    writer.writerows(_kept_rows(path, columns, update["point"], update["after"]))
    csv.DictWriter(out, fieldnames=columns).writerows(update["rows"])
    write_text_atomic(out.getvalue(), path)


class ResumeError(CheckpointError):
    """A resume asked for something the run cannot honour."""


@contextmanager
def deterministic(device: str | torch.device) -> Iterator[None]:
    """``torch.use_deterministic_algorithms(True)`` for a CPU ``device`` (kept as it
    was for CUDA, where some kernels have no deterministic version); restored on exit."""
    previous = torch.are_deterministic_algorithms_enabled()
    torch.use_deterministic_algorithms(torch.device(device).type == "cpu" or previous)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(previous)


def resume_settings(
    stored: Config,
    given: Config | Mapping[str, Any] | None,
    honoured: Mapping[str, str],
    where: str | os.PathLike,
) -> tuple[Config, dict[str, list[Any]]]:
    """The settings a resumed run continues with, and what changed.

    Args:
        stored: the run's settings (a frozen dataclass, read from ``config.json``).
        given: ``None`` (keep ``stored``), a mapping of the fields to change, or a
            whole config of ``stored``'s type.
        honoured: the fields a resume may change → what changing them means.
        where: the run's ``config.json`` (for messages).

    Returns:
        ``(settings, {field: [stored value, new value]})``.

    Raises:
        ResumeError: a field outside ``honoured`` differs, or an unknown field.
    """
    kind = type(stored)
    if given is None:
        return stored, {}
    if isinstance(given, Mapping):
        names = {f.name for f in dataclasses.fields(kind)}
        unknown = sorted(set(given) - names)
        if unknown:
            raise ResumeError(f"{where}: {kind.__name__} has no field(s) {unknown}")
        candidate = dataclasses.replace(stored, **given)
    elif isinstance(given, kind):
        candidate = given
    else:
        raise TypeError(
            f"resume settings must be None, a mapping or a {kind.__name__}, got {given!r}"
        )
    changed = {
        f.name: [getattr(stored, f.name), getattr(candidate, f.name)]
        for f in dataclasses.fields(kind)
        if getattr(stored, f.name) != getattr(candidate, f.name)
    }
    refused = [name for name in changed if name not in honoured]
    if refused:
        what = ", ".join(
            f"{n} (stored {changed[n][0]!r}, given {changed[n][1]!r})" for n in refused
        )
        raise ResumeError(
            f"{where}: a resume cannot change {what}: the run was trained with the stored "
            f"value. A resume may change only {sorted(honoured)}; leave the others out (or "
            "equal to the stored values), or start a new run directory"
        )
    return candidate, changed


class RunDir:
    """The files of one training run (see the module docstring).

    Args:
        path: the directory (created by :meth:`start`).
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)

    def __repr__(self) -> str:
        return f"RunDir({str(self.path)!r})"

    def file(self, name: str) -> Path:
        return self.path / name

    @property
    def config_path(self) -> Path:
        return self.path / CONFIG_FILE

    @property
    def exists(self) -> bool:
        """Whether the directory holds a run (a ``config.json``)."""
        return self.config_path.is_file()

    def has(self, name: str) -> bool:
        return (self.path / name).is_file()

    # ------------------------------------------------------------------ start / resume
    def check_new(self) -> None:
        """Raise :class:`CheckpointError` when the directory already holds a run."""
        if self.exists:
            raise CheckpointError(
                f"{self.path}: already holds a run ({CONFIG_FILE}); resume it (--resume, "
                "resume=True) or pick a new directory"
            )

    def check_resumable(self) -> None:
        """Raise :class:`CheckpointError` unless the directory holds a resumable run."""
        if not self.has(LAST_FILE):
            legacy = [(n, why) for n, why in LEGACY_RESUME_FILES.items() if self.has(n)]
            if legacy:
                name, why = legacy[0]
                raise CheckpointError(
                    f"{self.path / name}: refused — {why}. This run cannot be resumed; "
                    f"start a new run directory ({self.path / 'best.pt'} still loads)"
                )
            raise CheckpointError(f"{self.path}: nothing to resume (no {LAST_FILE})")
        if not self.exists:
            raise CheckpointError(f"{self.config_path}: nothing to resume (no run config)")

    def start(self, config: Mapping[str, Any], last: Mapping[str, Any]) -> None:
        """Begin a new run: ``last.pt`` (with empty views: nothing committed yet)
        first, ``config.json`` last (module docstring)."""
        self.check_new()
        self.path.mkdir(parents=True, exist_ok=True)
        for stale in (CHECKSUM_FILE, LAST_FILE):  # left by a start that died early
            if self.has(stale):
                (self.path / stale).unlink()
        self.save(LAST_FILE, {**last, VIEWS_KEY: {}})
        self.write_config(config)

    # ------------------------------------------------------------------ commits
    def commit(self, last: Mapping[str, Any], views: Mapping[str, Any]) -> None:
        """Record a point: ``last.pt`` holding ``views`` (the commit), then the views
        (:meth:`write_views`), in the order of the module docstring.

        Args:
            last: the resume state (tensors and plain values only).
            views: ``{"best": state dict or None, "logs": {name: log_update(...)},
                "json": {name: dict}}`` (each key optional).
        """
        stored = {**{k: _plain(v) for k, v in views.items() if k != "best"}}
        stored["best"] = views.get("best")
        self.save(LAST_FILE, {**last, VIEWS_KEY: stored})
        self.write_views(views)

    def write_views(self, views: Mapping[str, Any]) -> None:
        """The logs, then ``best.pt``, then the JSON files of ``views`` (idempotent);
        ``progress.json`` gets the SHA-256 of the ``best.pt`` on disk."""
        for name, update in (views.get("logs") or {}).items():
            write_log(self.file(name), update)
        if views.get("best") is not None:
            self.save(BEST_FILE, views["best"])
        for name, data in (views.get("json") or {}).items():
            if name == PROGRESS_FILE:
                best = self.file(BEST_FILE)
                data = {**data, BEST_SHA256_KEY: sha256_file(best) if best.is_file() else None}
            self.write_json(name, data)

    def restore_views(self, last: Mapping[str, Any]) -> dict[str, Any] | None:
        """On resume: write the views of ``last`` (a loaded ``last.pt``) again, which
        cuts every log back to its point and repairs a commit cut short by a kill; the
        temporary files such a kill left are removed first
        (:func:`remove_stale_temporaries`).

        Returns:
            The views, or ``None`` for a ``last.pt`` of an older version (without
            views): the trainer then cuts its logs back by point
            (:func:`log_update` with no rows).
        """
        remove_stale_temporaries(self.path)
        views = last.get(VIEWS_KEY) if isinstance(last, Mapping) else None
        if views is None:
            return None
        self.write_views(views)
        return dict(views)

    def record_resume(
        self, config: Mapping[str, Any], at: Mapping[str, Any], changed: Mapping[str, Any]
    ) -> dict[str, Any]:
        """Write ``config`` (the settings the run continues with) with one more entry
        ``{"at": at, "changed": changed}`` in ``"resumes"``; returns what was written."""
        entry = {"at": dict(at), "changed": dict(changed)}
        updated = {**config, "resumes": [*config.get("resumes", []), entry]}
        self.write_config(updated)
        return updated

    # ------------------------------------------------------------------ files
    def read_config(self) -> dict[str, Any]:
        return read_run_config(self.path)

    def write_config(self, config: Mapping[str, Any]) -> None:
        """``config.json`` (atomic), with the format and the checksum marker."""
        write_json_atomic(
            {**config, "format": CHECKPOINT_FORMAT, "checksum_file": CHECKSUM_FILE},
            self.config_path,
        )

    def save(self, name: str, obj: Any) -> None:
        """A checkpoint, atomically, with its checksum."""
        save_checkpoint(obj, self.path, name)

    def load(self, name: str, device: str | torch.device = "cpu") -> Any:
        """A checkpoint, checksum-verified, tensors only."""
        return load_checkpoint(self.path, name, device)

    def write_json(self, name: str, data: Mapping[str, Any]) -> None:
        write_json_atomic(data, self.path / name)

    def read_json(self, name: str, default: dict[str, Any] | None = None) -> dict[str, Any]:
        """A JSON file of the run (``default`` when absent and a default is given)."""
        if default is not None and not self.has(name):
            return default
        return read_json(self.path / name)

    def tensorboard_dir(self) -> Path | None:
        """``tensorboard/`` when the tensorboard package is installed, else ``None``
        (it is optional: the CSV files hold the same numbers)."""
        try:
            import tensorboard  # noqa: F401
        except ImportError:
            return None
        return self.path / "tensorboard"


def main(argv: list[str] | None = None) -> int:
    """``python -m mrpp_agents.runs.rundir DIR...``: record the checksums of run
    directories written before checksums existed (:func:`record_checksums`)."""
    parser = argparse.ArgumentParser(
        prog="python -m mrpp_agents.runs.rundir",
        description="Record the SHA-256 of every .pt of trusted run directories.",
    )
    parser.add_argument("run_dirs", nargs="+", type=Path)
    args = parser.parse_args(argv)
    for run_dir in args.run_dirs:
        read_run_config(run_dir)
        names = record_checksums(run_dir)
        print(f"{run_dir / CHECKSUM_FILE}: {', '.join(names) or 'no checkpoints'}")
    return 0


__all__ = [
    "LEGACY_RESUME_FILES",
    "VIEWS_KEY",
    "ResumeError",
    "RunDir",
    "deterministic",
    "log_update",
    "resume_settings",
    "write_log",
]


if __name__ == "__main__":
    raise SystemExit(main())
