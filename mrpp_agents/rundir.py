"""One run-directory lifecycle for every trainer: BC, RL fine-tuning, later DAgger.

A :class:`RunDir` is where one training run lives (the file table:
:mod:`mrpp_agents.checkpoint`). Its lifecycle, the same for
:func:`mrpp_agents.train.train` and :func:`mrpp_agents.rl.finetune`:

1. **Start** (:meth:`RunDir.start`) — refuse a directory that already holds a run
   (``config.json``); save the initial ``last.pt`` (with its checksum), then write
   ``config.json`` last: a directory with a run config is always resumable, and a
   start that fails before it leaves no run.
2. **Checkpoints** (:meth:`RunDir.save` / :meth:`RunDir.load`) — atomic writes, a
   SHA-256 in ``checksums.json`` for each, verified before every load, which reads
   tensors only (:func:`mrpp_agents.checkpoint.load_safely`).
3. **Resume** (:meth:`RunDir.check_resumable`, :func:`resume_settings`,
   :meth:`RunDir.record_resume`) — the stored settings are the run's; a resume may
   change only the settings the trainer can honour (its ``honoured`` table, documented
   per setting), anything else raises :class:`ResumeError` naming the setting, the
   stored and the given value. Every resume is appended to ``config.json``'s
   ``"resumes"`` (where it resumed and what it changed), and ``"training"`` always
   holds the settings the run continues with.

How a caller says "not given"
    ``given=None``: use the stored settings. A mapping ``{"epochs": 200}``: change
    only those fields (what a command line should pass: the flags the user typed). A
    full config object: compared field by field with the stored one (what a harness
    that rebuilds its config passes).

:func:`deterministic` is the determinism switch of every trainer:
``torch.use_deterministic_algorithms`` on for CPU runs, restored afterwards.

``python -m mrpp_agents.rundir DIR...`` records the checksums of run directories
written before checksums existed (:func:`mrpp_agents.checkpoint.record_checksums`;
only for files you trust). The shipped pretrained runs were given theirs this way.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

import torch

from mrpp_agents.checkpoint import (
    CHECKPOINT_FORMAT,
    CHECKSUM_FILE,
    CONFIG_FILE,
    LAST_FILE,
    CheckpointError,
    load_checkpoint,
    read_json,
    read_run_config,
    record_checksums,
    save_checkpoint,
    write_json_atomic,
)

LEGACY_RESUME_FILES: dict[str, str] = {
    "ppo_last.zip": (
        "a stable-baselines3 archive written by an older version of this package; such "
        "archives hold pickled objects that run code when loaded, so it is never read"
    ),
}
"""Resume files of older versions that are refused (name → why)."""

Config = TypeVar("Config")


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

    def start(self, config: Mapping[str, Any], last: Any) -> None:
        """Begin a new run: ``last.pt`` first, ``config.json`` last (module docstring)."""
        self.check_new()
        self.path.mkdir(parents=True, exist_ok=True)
        for stale in (CHECKSUM_FILE, LAST_FILE):  # left by a start that died early
            if self.has(stale):
                (self.path / stale).unlink()
        self.save(LAST_FILE, last)
        self.write_config(config)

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
    """``python -m mrpp_agents.rundir DIR...``: record the checksums of run
    directories written before checksums existed (:func:`record_checksums`)."""
    parser = argparse.ArgumentParser(
        prog="python -m mrpp_agents.rundir",
        description="Record the SHA-256 of every .pt of trusted run directories.",
    )
    parser.add_argument("run_dirs", nargs="+", type=Path)
    args = parser.parse_args(argv)
    for run_dir in args.run_dirs:
        read_run_config(run_dir)
        names = record_checksums(run_dir)
        print(f"{run_dir / CHECKSUM_FILE}: {', '.join(names) or 'no checkpoints'}")
    return 0


__all__ = ["LEGACY_RESUME_FILES", "ResumeError", "RunDir", "deterministic", "resume_settings"]


if __name__ == "__main__":
    raise SystemExit(main())
