"""The bench report: ``tables.md`` and PNG plots of a bench folder's records.

:func:`write_report` writes, into ``out_dir``:

``tables.md``
    A header (the preset's budget beside the paper's, seeds, hardware, versions, cell
    counts, which speed targets were not met; for the ``smoke`` preset a note that its
    numbers are a plumbing check, not results), Tables I–III laid out like the paper's
    with every cell ``ours (paper)`` and a detail table each (:mod:`.tables`), the speed
    figures as one table per benchmark, and the failed cells (``[F1]``, … footnotes) with
    their error and the last lines of their output (:mod:`.markdown`).
``table1_accuracy.png``, ``table2_sr_ft.png``, ``table3_ablation.png``
    :mod:`.plots`.
``finetune_gain.json``, ``finetune_gain.md``
    a preset with the fine-tuning experiment: :mod:`.finetune_gain`.
``dagger_gain.json``, ``dagger_gain.md``
    a preset with the DAgger-gain comparison: :mod:`.dagger_gain`.

The report is built from typed records (:mod:`mrpp_agents.bench.records`): grouped by
:mod:`.collect`, rendered by :mod:`.markdown` / :mod:`.tables` / :mod:`.plots`.

Run as ``python -m mrpp_agents.bench.report results.json [out_dir]`` (either
``results.json`` format; see :mod:`mrpp_agents.bench.results`).
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mrpp_agents.bench.report.collect import SeedStats, collect, seed_stats
from mrpp_agents.bench.report.dagger_gain import write_dagger_gain_report
from mrpp_agents.bench.report.finetune_gain import write_finetune_report
from mrpp_agents.bench.report.markdown import render_markdown
from mrpp_agents.bench.report.plots import write_plots
from mrpp_agents.bench.results import BenchResults


def write_report(results: BenchResults | dict[str, Any], out_dir: str | os.PathLike) -> list[Path]:
    """Write ``tables.md`` and the PNG plots of ``results`` into ``out_dir``.

    Args:
        results: a :class:`BenchResults`, or a ``results.json`` object of either format.
        out_dir: directory to write into (created if needed).

    Returns:
        The paths written: ``tables.md`` first, then each plot that had data (a plot
        without data now is removed if an older run left one), then an experiment's
        report files.
    """

    if not isinstance(results, BenchResults):
        results = BenchResults.from_json(results)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md = out / "tables.md"
    md.write_text(render_markdown(results), encoding="utf-8")
    written = [md, *write_plots(collect(results), out)]
    return written + write_finetune_report(results, out) + write_dagger_gain_report(results, out)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m mrpp_agents.bench.report results.json [out_dir]``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, help="results.json written by `mrpp bench`")
    parser.add_argument("out_dir", type=Path, nargs="?", help="default: the results' folder")
    args = parser.parse_args(argv)
    results = BenchResults.from_json(json.loads(args.results.read_text(encoding="utf-8")))
    for p in write_report(results, args.out_dir or args.results.parent):
        print(p)
    return 0


__all__ = ["SeedStats", "main", "render_markdown", "seed_stats", "write_report"]
