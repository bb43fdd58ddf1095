"""The DAgger loop: :func:`dagger` (what each phase does: :mod:`mrpp_agents.dagger`)."""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from tqdm.auto import tqdm

from mrpp_agents.bc.config import TrainConfig
from mrpp_agents.bc.records import check_same_run, data_record, tensorboard_writer
from mrpp_agents.bc.steps import split_metrics as offline
from mrpp_agents.bc.steps import train_epoch
from mrpp_agents.dagger.collect import Collection, collect_round, round_plan, state_sha256
from mrpp_agents.dagger.config import RESUMABLE, DaggerConfig
from mrpp_agents.dagger.provenance import round_records, run_sha256, verify_round
from mrpp_agents.data.loading import MultiRootDataset, make_loader
from mrpp_agents.evaluation.closed_loop import evaluate as closed_loop
from mrpp_agents.evaluation.worlds import validation_score
from mrpp_agents.nn import PolicyNet
from mrpp_agents.policies.protocol import TorchPolicy
from mrpp_agents.policies.registry import check_closed_loop, resolve_run_dir
from mrpp_agents.runs.checkpoint import (
    BEST_FILE,
    LAST_FILE,
    PROGRESS_FILE,
    load_network,
    load_state,
)
from mrpp_agents.runs.rundir import ResumeError, RunDir, deterministic, log_update, resume_settings
from mrpp_env.config import EnvConfig
from mrpp_env.datasets import DatasetReader, ShardError

ROUNDS_FILE = "rounds.csv"
DATA_DIR = "data"

ROUND_COLUMNS: tuple[str, ...] = (
    "round",
    "beta",
    "episodes",
    "new_snapshots",
    "aggregate_snapshots",
    "on_policy_accuracy",
    "executed_expert",
    "train_loss",
    "train_accuracy",
    "val_loss",
    "val_accuracy",
    "val_accuracy_2cm",
    "val_success_rate",
    "val_success_rate_ci_low",
    "val_success_rate_ci_high",
    "val_all_success_rate",
    "val_flowtime_increase_success",
    "val_makespan",
    "seconds",
    "best",
)
"""The columns of ``rounds.csv`` (round 0: the init policy, before any DAgger data)."""

CURVES: tuple[str, ...] = (
    "aggregate_snapshots",
    "on_policy_accuracy",
    "train_loss",
    "val_accuracy",
    "val_success_rate",
    "val_all_success_rate",
    "val_flowtime_increase_success",
)
"""The ``rounds.csv`` columns also written to TensorBoard (``dagger/<name>``, step =
round)."""


def round_folder(run: RunDir | Path, round_index: int) -> Path:
    """The data set folder of round ``round_index`` in a DAgger run directory."""
    path = run.path if isinstance(run, RunDir) else Path(run)
    return path / DATA_DIR / f"round-{round_index:03d}"


def _read_data(data: Path) -> DatasetReader:
    """The expert data set, with a message that names ``data`` when it is unusable."""
    if not data.is_dir():
        raise ValueError(f"data must be a data set folder (mrpp generate), got {str(data)!r}")
    try:
        reader = DatasetReader(data)
    except ShardError as error:
        raise ShardError(f"data {str(data)!r} is not a usable data set: {error}") from error
    if reader.split_size("train") == 0:
        raise ValueError(f"data {str(data)!r} has no training snapshots")
    return reader


def _check_compatible(net: PolicyNet, init: str, config: EnvConfig, data: Path) -> None:
    """Refuse an init network built for other observations than the data set's."""
    net_config = {"in_channels": 3, **net.config()}  # config() omits the default 3
    wanted = {
        "in_channels": config.map_channels,
        "map_size": config.local_map_size,
        "n_actions": config.n_actions,
        "r_com": config.r_com,
    }
    for key, value in wanted.items():
        if key in net_config and net_config[key] != value:
            raise ValueError(
                f"init {init!r} was built for {key}={net_config[key]!r}, but data "
                f"{str(data)!r} has {key}={value!r}: train the init on this data set's env"
            )


def _score(row: Mapping[str, Any]) -> tuple[float, float]:
    """Closed-loop validation: :func:`~mrpp_agents.evaluation.worlds.validation_score`."""
    return validation_score(row["val_success_rate"], row["val_flowtime_increase_success"])


@dataclass(frozen=True)
class _Resume:
    stored: dict[str, Any]
    changed: dict[str, list[Any]]


def dagger(
    init: str | os.PathLike,
    data: str | os.PathLike,
    out: str | os.PathLike,
    config: DaggerConfig | Mapping[str, Any] | None = None,
    resume: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """DAgger from the BC policy ``init`` on expert data set ``data`` into run ``out``.

    Args:
        init: a BC run directory (:func:`mrpp_agents.bc.train.train`) or a pretrained name;
            its ``best.pt`` starts the run.
        data: the expert data set folder the init was trained on (its train split is
            round 0 of the aggregate, its val split the validation accuracy).
        out: the run directory (created; must not hold a run unless ``resume``).
        config: the settings. New run: a :class:`DaggerConfig`, a mapping of its
            fields, or ``None`` (defaults). Resume: ``None`` keeps the stored settings,
            a mapping changes only the fields it names, a :class:`DaggerConfig` is
            compared field by field; only :data:`~mrpp_agents.dagger.RESUMABLE` fields
            may change.
        resume: continue the run in ``out`` (from its last finished phase).
        progress: show the bars and one line per round.

    Returns:
        ``{"out", "rounds", "init", "best", "final", "rows"}``: the ``rounds.csv`` rows
        (dicts of :data:`ROUND_COLUMNS`) of the init policy (round 0), of the best round
        (the one ``best.pt`` holds) and of the last round, and all rows.

    Raises:
        ValueError: a bad ``init`` (neither a run directory nor a pretrained name), a
            ``data`` folder that is not a data set (:class:`~mrpp_env.datasets.
            ShardError`), or an init network built for other observations.
        CheckpointError: ``out`` holds a run and ``resume`` is false, or has nothing to
            resume; ResumeError (a subclass) for a change a resume cannot honour.
    """
    data = Path(data)
    reader = _read_data(data)
    init_dir = resolve_run_dir(init, name="init")
    check_closed_loop(init_dir)  # DAgger rolls it out with its real neighbours
    run = RunDir(out)
    if resume:
        run.check_resumable()
        stored = run.read_config()
        cfg, changed = resume_settings(
            DaggerConfig.from_json(stored["training"]["dagger"]), config, RESUMABLE, run.config_path
        )
        resumed: _Resume | None = _Resume(stored, changed)
    else:
        run.check_new()
        cfg = DaggerConfig(**config) if isinstance(config, Mapping) else config or DaggerConfig()
        resumed = None
    net = load_network(init_dir, BEST_FILE, device=cfg.device)
    _check_compatible(net, str(init), reader.config, data)
    with deterministic(cfg.device):
        loop = _Loop(str(init), net, data, reader, run, cfg, resumed, progress)
        return loop.execute()


class _Loop:
    """One DAgger run directory: its state, its rounds, its files."""

    def __init__(
        self,
        init: str,
        net: PolicyNet,
        data: Path,
        reader: DatasetReader,
        run: RunDir,
        cfg: DaggerConfig,
        resumed: _Resume | None,
        progress: bool,
    ) -> None:
        self.net, self.data, self.run, self.cfg, self.progress = net, data, run, cfg, progress
        self.env_config = reader.config
        self.dataset = str(reader.manifest["dataset"])
        self.device = torch.device(cfg.device)
        self.optimizer = torch.optim.Adam(
            net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay
        )
        now = {
            "model": net.config(),
            "training": {"dagger": cfg.to_json(), "init": init},
            "data": data_record(data),
        }
        self.rows: list[dict[str, Any]] = []
        self.best: dict[str, Any] | None = None
        self.done = 0
        self.betas = cfg.betas()
        if resumed is None:
            self.init = init
            run.start(now, self._state())
        else:
            stored = resumed.stored
            changed = {**resumed.changed, **check_same_run(stored, now, run)}
            self.init = str(stored["training"]["init"])  # the provenance of every round
            last = run.load(LAST_FILE, self.device)
            load_state(net, last["model"], run.file(LAST_FILE))
            self.optimizer.load_state_dict(last["optimizer"])
            torch.set_rng_state(last["torch_rng"])
            self.done = int(last["round"])
            self.rows = [dict(r) for r in last["rows"]]
            run.restore_views(last)  # a best.pt cut off from its commit
            self.best = dict(last["best"]) if last["best"] is not None else None
            if cfg.rounds < self.done:
                raise ResumeError(
                    f"{run.config_path}: rounds={cfg.rounds}, but {self.done} rounds are "
                    "already done; give a total of at least that many"
                )
            self._check_rounds(last.get("round_files"))
            training = {**stored["training"], "dagger": cfg.to_json()}
            run.record_resume(
                {**stored, **now, "training": training}, {"round": self.done}, changed
            )
        self.writer = tensorboard_writer(run)
        self._write_views(finished=False)

    # ------------------------------------------------------------------ state
    def _state(self) -> dict[str, Any]:
        """``last.pt``: the network and optimizer after ``round`` rounds, the torch RNG,
        and every round's row (tensors and plain values only)."""
        return {
            "model": self.net.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "round": self.done,
            "rows": self.rows,
            "best": self.best,
            "torch_rng": torch.get_rng_state(),
            "round_files": round_records([round_folder(self.run, k) for k in self._finished()]),
        }

    def _finished(self) -> range:
        """The finished rounds that own a data folder (none in a step control)."""
        return range(1, self.done + 1) if self.cfg.collects else range(0)

    def _check_rounds(self, records: list[dict[str, str]] | None) -> None:
        """Verify every finished round's folder against this run
        (:func:`~mrpp_agents.dagger.provenance.verify_round`; ``records``: ``last.pt``'s
        ``"round_files"``, ``None`` in an older ``last.pt``)."""
        for k in self._finished():
            record = records[k - 1] if records is not None and len(records) >= k else None
            verify_round(round_folder(self.run, k), self._plan(k, None), record)

    def _plan(self, k: int, policy_sha256: str | None) -> dict[str, Any]:
        """Round ``k``'s manifest fields (collected by weights ``policy_sha256``;
        ``None``: the plan without that field, for :meth:`_check_rounds`)."""
        data = data_record(self.data)
        provenance = {
            "init": self.init,
            "run_sha256": run_sha256(self.net.config(), self.init, data, self.cfg),
            "parent": {key: v for key, v in data.items() if key != "root"},
        }
        if policy_sha256 is not None:
            provenance["policy_sha256"] = policy_sha256
        return round_plan(
            self.env_config,
            self.dataset,
            self.cfg.seed,
            k,
            self.cfg.episodes_per_round,
            self.betas[k - 1],
            self.cfg.safety,
            provenance,
        )

    def _views(self, best: dict[str, Any] | None, finished: bool) -> dict[str, Any]:
        """``best.pt`` (when this round is the best), ``rounds.csv`` and
        ``progress.json``, from the rows of ``last.pt`` (:meth:`RunDir.commit`)."""
        progress = {
            "rounds_done": self.done,
            "best": self.best,
            "rows": self.rows,
            "finished": finished,
        }
        return {
            "best": best,
            "logs": {ROUNDS_FILE: log_update(ROUND_COLUMNS, "round", self.rows)},
            "json": {PROGRESS_FILE: progress},
        }

    def _write_views(self, finished: bool) -> None:
        """``rounds.csv`` and ``progress.json``, rewritten from the rows of ``last.pt``."""
        self.run.write_views(self._views(None, finished))

    # ------------------------------------------------------------------ phases
    def _roots(self, through: int) -> list[Path]:
        """The aggregate after round ``through``: the expert data and every round's
        collection (the expert data alone in a step control)."""
        rounds = range(1, through + 1) if self.cfg.collects else range(0)
        return [self.data, *(round_folder(self.run, k) for k in rounds)]

    def _validate(self) -> dict[str, Any]:
        """Accuracy on the expert val split and closed-loop success on the val worlds."""
        cfg = self.cfg
        val = offline(
            self.net, make_loader(self.data, "val", batch_size=64, shuffle=False), self.device
        )
        self.net.eval()
        result = closed_loop(
            TorchPolicy(self.net, device=self.device),
            map_type=self.env_config.map_type,
            maps=cfg.val_maps,
            seed=cfg.val_seed,
            safety=cfg.safety,
            workers=cfg.workers,
            base_config=self.env_config,
            device=cfg.device,
            progress=False,
        )
        s = result.summary
        return {
            "val_loss": val["loss"],
            "val_accuracy": val["accuracy"],
            "val_accuracy_2cm": val["accuracy_2cm"],
            "val_success_rate": s["success_rate"]["value"],
            "val_success_rate_ci_low": s["success_rate"]["ci_low"],
            "val_success_rate_ci_high": s["success_rate"]["ci_high"],
            "val_all_success_rate": s["all_success_rate"]["value"],
            "val_flowtime_increase_success": s["flowtime_increase_success"]["value"],
            "val_makespan": s["makespan"]["value"],
        }

    def _finish_round(self, row: dict[str, Any]) -> None:
        """Commit the round: ``last.pt`` (the state of record), then ``rounds.csv``,
        ``best.pt`` (a new best) and ``progress.json`` (:meth:`RunDir.commit`)."""
        row["best"] = self.best is None or _score(row) > _score(self.best)
        if row["best"]:
            self.best = row
        self.rows.append(row)
        self.done = int(row["round"])
        best = self.net.state_dict() if row["best"] else None
        self.run.commit(self._state(), self._views(best, finished=False))
        if self.writer is not None:
            for name in CURVES:
                self.writer.add_scalar(f"dagger/{name}", row[name], row["round"])
            self.writer.flush()

    def _round_zero(self) -> dict[str, Any]:
        started = time.perf_counter()
        size = len(MultiRootDataset(self._roots(0), "train"))
        return {
            "round": 0,
            "beta": 1.0,
            "episodes": 0,
            "new_snapshots": 0,
            "aggregate_snapshots": size,
            "on_policy_accuracy": math.nan,
            "executed_expert": 1.0,
            "train_loss": math.nan,
            "train_accuracy": math.nan,
            **self._validate(),
            "seconds": round(time.perf_counter() - started, 2),
        }

    def _collect(self, k: int) -> Collection | None:
        """Round ``k``'s on-policy states with the current weights (``None`` in a step
        control, which collects nothing)."""
        if not self.cfg.collects:
            return None
        plan = self._plan(k, state_sha256(self.net.state_dict()))
        return collect_round(
            self.net, round_folder(self.run, k), plan, self.env_config, self.progress
        )

    def _round(self, k: int) -> dict[str, Any]:
        cfg = self.cfg
        started = time.perf_counter()
        # ------------------------------------------------------------ 1. collect
        collected = self._collect(k)
        # ------------------------------------------------------------ 2. train
        aggregate = MultiRootDataset(self._roots(k), "train")
        steps = TrainConfig(
            iterations=cfg.steps_per_round,
            batch_size=cfg.batch_size,
            lr=cfg.lr,
            weight_decay=cfg.weight_decay,
            seed=cfg.seed,
            num_workers=cfg.num_workers,
            device=cfg.device,
            augment=cfg.augment,
        )
        bar = tqdm(
            total=cfg.steps_per_round,
            desc=f"train round {k}",
            unit="it",
            leave=False,
            disable=not self.progress,
        )
        fit = train_epoch(self.net, self.optimizer, aggregate, steps, k, self.device, bar)
        bar.close()
        # ------------------------------------------------------------ 3. validate
        return {
            "round": k,
            "beta": self.betas[k - 1],
            "episodes": collected.episodes if collected else 0,
            "new_snapshots": collected.snapshots if collected else 0,
            "aggregate_snapshots": len(aggregate),
            "on_policy_accuracy": collected.on_policy_accuracy if collected else math.nan,
            "executed_expert": collected.executed_expert if collected else math.nan,
            "train_loss": fit["loss"],
            "train_accuracy": fit["accuracy"],
            **self._validate(),
            "seconds": round(time.perf_counter() - started, 2),
        }

    # ------------------------------------------------------------------ the run
    def execute(self) -> dict[str, Any]:
        cfg = self.cfg
        bar = tqdm(
            total=cfg.rounds,
            initial=min(self.done, cfg.rounds),
            desc="dagger",
            unit="round",
            disable=not self.progress,
        )
        if not self.rows:
            self._finish_round(self._round_zero())
            self._report(bar, self.rows[-1])
        for k in range(self.done + 1, cfg.rounds + 1):
            self._finish_round(self._round(k))
            bar.update(1)
            self._report(bar, self.rows[-1])
        bar.close()
        self._write_views(finished=True)
        if self.writer is not None:
            self.writer.close()
        return {
            "out": str(self.run.path),
            "rounds": self.done,
            "init": self.rows[0],
            "best": self.best,
            "final": self.rows[-1],
            "rows": self.rows,
        }

    def _report(self, bar: tqdm, row: dict[str, Any]) -> None:
        bar.set_postfix(
            aggregate=row["aggregate_snapshots"],
            val_acc=f"{row['val_accuracy']:.3f}",
            val_sr=f"{row['val_success_rate']:.3f}",
        )
        if self.progress:
            tqdm.write(
                f"round {row['round']}: aggregate {row['aggregate_snapshots']} snapshots "
                f"(+{row['new_snapshots']}), on-policy accuracy {row['on_policy_accuracy']:.3f}, "
                f"val accuracy {row['val_accuracy']:.3f}, val SR {row['val_success_rate']:.3f}"
                + (" (best)" if row["best"] else "")
                + f" [{row['seconds']:.0f} s]",
                file=sys.stderr,  # beside the bars: stdout keeps the command's result
            )


__all__ = [
    "CURVES",
    "DATA_DIR",
    "PROGRESS_FILE",
    "ROUNDS_FILE",
    "ROUND_COLUMNS",
    "dagger",
    "round_folder",
]
