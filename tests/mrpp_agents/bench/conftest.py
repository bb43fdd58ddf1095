"""Shared fixtures of the bench tests."""

from __future__ import annotations

import pytest


@pytest.fixture
def fake_cell():
    """A stand-in for ``harness.run_cell``'s work: ``fake_cell(cell)`` finishes the cell at
    once with made-up but well-formed values (:mod:`mrpp_agents.bench.records.checks`)."""
    pytest.importorskip("torch")
    from mrpp_agents.bench.records import (
        CompareRecord,
        DataRecord,
        RuleRecord,
        Summary,
        TrainRecord,
    )

    def fake(cell):
        if isinstance(cell, TrainRecord):
            return cell.finished(test_accuracy=0.5, val_accuracy=0.5, parameters=1,
                                 run_dir=f"runs/{cell.key}")  # fmt: skip
        if isinstance(cell, RuleRecord):
            return cell.finished(test_accuracy=0.5, run_dir=f"runs/{cell.key}")
        if isinstance(cell, DataRecord):
            return cell.finished(snapshots=1, bytes_per_snapshot=1.0)
        if isinstance(cell, CompareRecord):
            return cell.finished(diff=Summary.from_json({"accuracy": 0.0}))
        return cell.finished()

    return fake
