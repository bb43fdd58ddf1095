"""The speed benchmarks as library code: ``env`` (:mod:`mrpp_agents.bench.speed.env_measure` plus the VMAS
comparison, :mod:`.env`), ``data`` (:mod:`.data`) and ``policy`` (:mod:`.policy`).

Each benchmark module has ``main(argv) -> int`` (its command line; exit 0 whether or not
a target is met, non-zero only on a real error), a ``measure(...)`` function returning
the nested details and a ``figures(details)`` function turning details into
:class:`mrpp_agents.bench.speed.report.Figure` headline numbers with their targets. Run one as::

    python -m mrpp_agents.bench.speed {env,data,policy} [options] [--json OUT]

(``benchmarks/env_speed.py``, ``data_speed.py`` and ``policy_speed.py`` are the same
commands). The bench harness runs each in a subprocess (the env benchmark pins its
process to one core) and keeps the report and the command's last output lines.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from mrpp_agents.bench.speed.report import Figure, SpeedReport, Target


@dataclass(frozen=True)
class SpeedBenchmark:
    """One speed benchmark: ``module`` has ``main(argv)`` and ``figures(details)``;
    ``single_thread``: run it with :data:`mrpp_agents.bench.speed.timing.THREAD_VARIABLES` set to 1;
    ``light``: ``(flag, module)``, a module without torch that runs the same command
    line when ``flag`` is given (the env benchmark without VMAS: importing torch would
    cost more than the measurement in the ``smoke`` preset)."""

    name: str
    module: str
    title: str
    single_thread: bool = False
    light: tuple[str, str] | None = None

    def load(self) -> Any:
        return importlib.import_module(self.module)

    def module_for(self, args: Sequence[str]) -> str:
        """The module that runs command-line ``args``."""
        if self.light is not None and self.light[0] in args:
            return self.light[1]
        return self.module


BENCHMARKS: dict[str, SpeedBenchmark] = {
    b.name: b
    for b in (
        SpeedBenchmark(
            "env",
            "mrpp_agents.bench.speed.env",
            "env, lidar, expert (1 core)",
            single_thread=True,
            light=("--skip-vmas", "mrpp_agents.bench.speed.env_measure"),
        ),
        SpeedBenchmark("data", "mrpp_agents.bench.speed.data", "data sets and loading"),
        SpeedBenchmark("policy", "mrpp_agents.bench.speed.policy", "policy networks"),
    )
}
"""Benchmark name → :class:`SpeedBenchmark` (the harness's speed cells, in order)."""


def figures_from_details(name: str, details: dict[str, Any]) -> tuple[Figure, ...]:
    """Headline figures of benchmark ``name``'s ``details`` (also of the raw JSON the
    ``benchmarks/*_speed.py`` scripts wrote before reports existed)."""
    if name not in BENCHMARKS:
        raise ValueError(f"speed benchmark must be one of {sorted(BENCHMARKS)}, got {name!r}")
    return BENCHMARKS[name].load().figures(details)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m mrpp_agents.bench.speed NAME [options]``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in BENCHMARKS:
        names = ", ".join(BENCHMARKS)
        got = repr(argv[0]) if argv else "nothing"
        print(
            f"usage: python -m mrpp_agents.bench.speed {{{names}}} [options]; got {got}",
            file=sys.stderr,
        )
        return 2
    prog = f"python -m mrpp_agents.bench.speed {argv[0]}"
    return BENCHMARKS[argv[0]].load().main(argv[1:], prog=prog)


__all__ = ["BENCHMARKS", "Figure", "SpeedBenchmark", "SpeedReport", "Target", "main"]
