"""Speed cells: one speed benchmark of :mod:`mrpp_agents.bench.speed`, run in a subprocess."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from mrpp_agents.bench.records import keys
from mrpp_agents.bench.records.base import CellRecord, RunContext
from mrpp_agents.bench.records.errors import CellError, tail_lines
from mrpp_agents.bench.speed import BENCHMARKS
from mrpp_agents.bench.speed.report import Figure, SpeedReport, dumps_details
from mrpp_agents.bench.speed.timing import THREAD_VARIABLES

if TYPE_CHECKING:
    from mrpp_agents.bench.presets import Preset

SPEED_TIMEOUT_S = 3600
"""A speed benchmark that runs longer is stopped and its cell fails."""

OUTPUT_LINES = 200
"""At most this many lines of a speed benchmark's output are kept in its record."""


@dataclass(frozen=True, kw_only=True)
class SpeedRecord(CellRecord):
    """Run speed benchmark ``name`` (``python -m <its module> <preset args> --json F`` in
    a subprocess; single-threaded environment variables for the env benchmark).

    Key: ``speed/{name}``. Results: the headline ``figures`` (with their targets),
    ``details`` (every number, as JSON text), ``notes``, and ``log_tail`` (the command's
    last output lines). A missed target leaves the status ``"ok"``: :attr:`target_met`
    says whether every target was met; only a non-zero exit (or no report) fails.
    """

    kind: ClassVar[str] = "speed"
    stage: ClassVar[int] = 5
    report_as: ClassVar[str] = "speed"
    _decoders: ClassVar[dict] = {
        "figures": lambda fs: tuple(Figure.from_json(f) for f in fs),
        "details": lambda d: d if isinstance(d, str) else dumps_details(d),
    }

    table: str = "speed"
    name: str
    figures: tuple[Figure, ...] = ()
    details: str | None = None
    notes: tuple[str, ...] = ()

    @property
    def key(self) -> str:
        return keys.speed(self.name)

    @property
    def report(self) -> SpeedReport:
        return SpeedReport(self.name, self.figures, self.details or "{}", self.notes)

    @property
    def target_met(self) -> bool | None:
        """``True``/``False``: every target met or not; ``None``: not run, or no targets."""
        return self.report.targets_met if self.ok else None

    def to_json(self) -> dict[str, Any]:
        out = super().to_json()
        out["details"] = None if self.details is None else json.loads(self.details)
        out["target_met"] = self.target_met
        return out

    @classmethod
    def _from_fields(cls, data: dict[str, Any]) -> SpeedRecord:
        return super()._from_fields({k: v for k, v in data.items() if k != "target_met"})

    @classmethod
    def plan(cls, preset: Preset, only: frozenset[str]) -> list[SpeedRecord]:
        return [cls(name=name) for name in BENCHMARKS] if "speed" in only else []

    def command(self, preset: Preset, json_path: Path) -> list[str]:
        """The benchmark's command line for ``preset``."""
        args = preset.speed_args_of(self.name)
        return [
            sys.executable,
            "-m",
            BENCHMARKS[self.name].module_for(args),
            *args,
            "--json",
            str(json_path),
        ]

    def run(self, ctx: RunContext) -> SpeedRecord:
        env = dict(os.environ, PYTHONUNBUFFERED="1")  # output and traceback in order
        if BENCHMARKS[self.name].single_thread:
            env.update({v: "1" for v in THREAD_VARIABLES})
        with tempfile.TemporaryDirectory(prefix="mrpp-speed-") as tmp:
            target = Path(tmp) / "report.json"
            command = self.command(ctx.preset, target)
            shown = " ".join(["python", *command[1:-2]])
            try:
                done = subprocess.run(
                    command,
                    stdout=subprocess.PIPE,
                    stderr=subprocess.STDOUT,
                    text=True,
                    timeout=SPEED_TIMEOUT_S,
                    env=env,
                )
            except subprocess.TimeoutExpired as error:
                out = error.stdout if isinstance(error.stdout, str) else ""
                raise CellError(
                    f"`{shown}` ran over {SPEED_TIMEOUT_S} s", tail_lines(out)
                ) from None
            tail = tail_lines(done.stdout, OUTPUT_LINES)
            if done.returncode != 0:
                raise CellError(f"`{shown}` exited with status {done.returncode}", tail)
            if not target.is_file():
                raise CellError(f"`{shown}` wrote no report", tail)
            report = SpeedReport.from_json(json.loads(target.read_text()))
        return self.finished(
            figures=report.figures, details=report.details, notes=report.notes, log_tail=tail
        )
