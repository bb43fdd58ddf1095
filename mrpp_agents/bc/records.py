"""The records of a behaviour-cloning run directory (layout:
:mod:`mrpp_agents.runs.checkpoint`; lifecycle: :mod:`mrpp_agents.runs.rundir`).

``metrics.csv`` (:data:`METRIC_FIELDS`, one row per epoch, :func:`metrics_log`),
``test_metrics.json`` (:data:`TEST_FILE`), ``config.json``'s ``"data"``
(:func:`data_record`), the resume check against the stored network and data set
(:func:`check_same_run`) and the optional TensorBoard writer
(:func:`tensorboard_writer`). Used by :func:`mrpp_agents.bc.train.train` (which
re-exports these names) and by ``mrpp_agents.dagger``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mrpp_agents.runs.checkpoint import sha256_file
from mrpp_agents.runs.rundir import ResumeError, RunDir, log_update
from mrpp_env.config import OBSERVATION_EXTRAS

__all__ = [
    "METRICS_FILE",
    "METRIC_FIELDS",
    "TEST_FILE",
    "metrics_log",
    "check_same_run",
    "data_record",
    "tensorboard_writer",
    "test_record",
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
    """``config.json``'s ``"data"``: the folder, the data set's name, its manifest's hash
    and, for a data set with extra map channels, the fields that add them
    (:data:`mrpp_env.config.OBSERVATION_EXTRAS`: ``trail_length``, ``memory_scale``;
    the env observation the network needs in closed loop; absent at 0, so other runs'
    records are unchanged)."""
    from mrpp_env.datasets import DatasetReader
    from mrpp_env.datasets.writer import MANIFEST

    reader = DatasetReader(data)
    record = {
        "root": str(data.resolve()),
        "dataset": str(reader.manifest["dataset"]),
        "manifest_sha256": sha256_file(data / MANIFEST),
    }
    for name in OBSERVATION_EXTRAS:
        if getattr(reader.config, name):
            record[name] = getattr(reader.config, name)
    return record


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


def metrics_log(rows: list[dict[str, Any]], after: int | None) -> dict[str, Any]:
    """``metrics.csv``'s update in a commit (:func:`mrpp_agents.runs.rundir.log_update`):
    the rows of epochs ``<= after``, then ``rows``. A resume re-applies the update of
    ``last.pt``, so rows of epochs whose ``last.pt`` was never saved are dropped."""
    return log_update(METRIC_FIELDS, "epoch", rows, after)


def tensorboard_writer(run: RunDir):
    folder = run.tensorboard_dir()
    if folder is None:  # tensorboard is optional: metrics.csv has the same numbers
        return None
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(str(folder))


def test_record(
    test: dict[str, float], best_val_accuracy: float, spec: Any, parameters: int, seed: int
) -> dict[str, Any]:
    """The ``test_metrics.json`` of a run: the best checkpoint's test metrics
    (:func:`mrpp_agents.bc.steps.split_metrics`: accuracy, within 2 cm, regret in metres,
    loss, robots), its best validation accuracy, the model (``spec.name``, ``spec.hops``),
    its trained parameter count and the run's seed."""
    return {
        "test_accuracy": test["accuracy"],
        "test_accuracy_2cm": test["accuracy_2cm"],
        "test_regret_m": test["regret_m"],
        "test_loss": test["loss"],
        "test_robots": test["robots"],
        "best_val_accuracy": best_val_accuracy,
        "model": spec.name,
        "hops": spec.hops,
        "parameters": parameters,
        "seed": seed,
    }
