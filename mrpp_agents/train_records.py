"""The records of a behaviour-cloning run directory (layout:
:mod:`mrpp_agents.checkpoint`; lifecycle: :mod:`mrpp_agents.rundir`).

``metrics.csv`` (:data:`METRIC_FIELDS`, one row per epoch, :class:`MetricsCsv`),
``test_metrics.json`` (:data:`TEST_FILE`), ``config.json``'s ``"data"``
(:func:`data_record`), the resume check against the stored network and data set
(:func:`check_same_run`) and the optional TensorBoard writer
(:func:`tensorboard_writer`). Used by :func:`mrpp_agents.train.train` (which
re-exports these names) and by ``mrpp_agents.dagger``.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

from mrpp_agents.checkpoint import sha256_file
from mrpp_agents.rundir import ResumeError, RunDir

__all__ = [
    "METRICS_FILE",
    "METRIC_FIELDS",
    "TEST_FILE",
    "MetricsCsv",
    "check_same_run",
    "data_record",
    "tensorboard_writer",
]

METRIC_FIELDS = (
    "epoch",
    "step",
    "lr",
    "train_loss",
    "train_accuracy",
    "val_loss",
    "val_accuracy",
    "seconds",
)
METRICS_FILE = "metrics.csv"
TEST_FILE = "test_metrics.json"


def data_record(data: Path) -> dict[str, Any]:
    """``config.json``'s ``"data"``: the folder, the data set's name, its manifest's hash."""
    from mrpp_env.datasets import DatasetReader
    from mrpp_env.datasets.generate import MANIFEST

    return {
        "root": str(data.resolve()),
        "dataset": str(DatasetReader(data).manifest["dataset"]),
        "manifest_sha256": sha256_file(data / MANIFEST),
    }


def check_same_run(
    stored: dict[str, Any], now: dict[str, Any], run: RunDir
) -> dict[str, list[Any]]:
    """Refuse a resume with another network or data set; return the honoured changes
    (a moved data set folder)."""
    if stored["model"] != now["model"]:
        keys = sorted(set(stored["model"]) | set(now["model"]))
        diff = {k: (stored["model"].get(k), now["model"].get(k)) for k in keys}
        diff = {k: v for k, v in diff.items() if v[0] != v[1]}
        raise ResumeError(
            f"{run.config_path}: the run was started with another network "
            f"({', '.join(f'{k}: stored {a!r}, given {b!r}' for k, (a, b) in diff.items())})"
        )
    old, new = stored.get("data", {}), now["data"]
    for key in ("dataset", "manifest_sha256"):
        if key in old and old[key] != new[key]:
            raise ResumeError(
                f"{run.config_path}: the run was trained on another data set ({key} stored "
                f"{old[key]!r}, the data at {new['root']} has {new[key]!r}); pass its --data"
            )
    return {"data.root": [old.get("root"), new["root"]]} if old.get("root") != new["root"] else {}


class MetricsCsv:
    """``metrics.csv``: a header for a new run; on resume, rows beyond the resumed
    epoch (written by an epoch whose ``last.pt`` was never saved) are dropped."""

    def __init__(self, path: Path, start_epoch: int) -> None:
        self.path = path
        rows: list[list[str]] = []
        if start_epoch and path.is_file():
            with path.open(newline="") as f:
                rows = [r for r in list(csv.reader(f))[1:] if r and int(r[0]) <= start_epoch]
        with path.open("w", newline="") as f:
            csv.writer(f).writerows([METRIC_FIELDS, *rows])

    def append(self, row: dict[str, Any]) -> None:
        with self.path.open("a", newline="") as f:
            csv.writer(f).writerow([row[k] for k in METRIC_FIELDS])


def tensorboard_writer(run: RunDir):
    folder = run.tensorboard_dir()
    if folder is None:  # tensorboard is optional: metrics.csv has the same numbers
        return None
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(str(folder))
