"""Behaviour cloning of a :class:`mrpp_agents.nn.PolicyNet` on an expert data set.

Protocol (the paper's defaults): Adam (lr 1e-3, weight decay 1e-4), batches of 16 team
snapshots, cross-entropy on the expert label of every live robot, ``ReduceLROnPlateau``
on the validation loss (torch's defaults: factor 0.1, patience 10 epochs), ``epochs`` ×
``iterations`` optimizer steps (paper: 100 × 1000); the checkpoint with the best
validation accuracy is kept and its test accuracy written to the run directory.

Epochs and data order
    Epoch ``e`` draws ``iterations`` batches from shuffled passes over the training
    split whose order is seeded by ``(seed, e)`` (:func:`mrpp_agents.data.loading.make_loader`),
    continuing into a new pass when one ends. So a resumed run (``resume=True``)
    restarts at the first unfinished epoch with exactly the data it would have seen,
    and the same seed gives the same run on CPU (``torch.use_deterministic_algorithms``
    is switched on for CPU runs and restored afterwards), whatever the number of loader workers.
    ``augment="d4"`` turns each drawn training snapshot by a random symmetry of the
    square, seeded with the order (:mod:`mrpp_agents.data.augment`); val and test never are.
Accuracy
    Correct predictions / all live robots of a split (DESIGN.md §7), network in eval
    mode.
Resume
    ``resume=True`` continues the run in ``out`` from its ``last.pt`` with the stored
    settings (:mod:`mrpp_agents.runs.rundir`). ``config`` is then ``None`` (keep them), a
    mapping of the fields to change, or a whole :class:`TrainConfig` compared field by
    field. A resume honours (:data:`RESUMABLE`) ``epochs`` (a new total, not below the
    epochs done), ``num_workers`` (the data order does not depend on it) and ``device``
    (recorded; a change of device is not bit-reproducible); it refuses every other
    change (``lr``, ``batch_size``, ``iterations``, ``weight_decay``, ``seed``), a
    different network (name, hops, options) and a different data set (name, or the
    manifest's SHA-256 when recorded) with :class:`~mrpp_agents.runs.rundir.ResumeError`.
    A moved data set folder (same manifest) is fine and recorded.
Shuffled-neighbour control (``TrainConfig.neighbours="shuffled"``)
    Every batch of training, validation and test has its senders remapped to robots of
    other team snapshots of other worlds (:mod:`mrpp_agents.data.controls`), checked
    before the run starts; ``metrics.csv`` and ``test_metrics.json`` are then the
    control's. Open loop only: ``load_policy`` refuses the run.

Speed (CPU and GPU; :class:`TrainConfig` ``channels_last``, ``threads``, ``amp``, ``compile``)
    ``channels_last=True`` runs the encoder in channels-last memory format (oneDNN's
    native layout for its convolutions; 1.1-1.4x faster CPU steps of the CNN here). It
    is off by default because torch's CPU BatchNorm is less precise in that layout: a
    relative error of ~1e-4 in the normalised activations and a few per cent in the
    gradients against a float64 reference, where the default layout is at ~1e-6
    (``tests/test_train_speed.py``). ``threads`` sets torch's
    threads for the run (0: leave torch's setting): on a machine shared with other busy
    processes one thread per training run beats two (the threads wait on each other at
    every operation), measured by ``benchmarks/policy_speed.py``. ``amp=True`` runs the
    forward pass under autocast, float16 with a gradient scaler on CUDA, bfloat16 on CPU
    (oneDNN's AMX kernels where the CPU has them; it changes the numerics, so it is off
    by default). On CUDA a run also sets ``torch.backends.cudnn.benchmark`` (restored
    afterwards), pins the loader's batches and copies them with ``non_blocking=True``.
    ``compile=True`` wraps the network in ``torch.compile`` (a minute of compilation on
    a CPU; the weights and checkpoints are the plain module's). With ``num_workers > 0``
    one loader with persistent workers serves every epoch, re-seeded per epoch, so the
    batches are exactly those of a fresh loader per epoch. The ``mrpp`` command sets
    ``OMP_WAIT_POLICY=PASSIVE`` unless it is set (:func:`mrpp_agents.cli.main`).

Run directory layout: :mod:`mrpp_agents.runs.checkpoint`; lifecycle: :mod:`mrpp_agents.runs.rundir`.

Modules: this one owns :func:`train` (the run: resume, the loop, the test of the best
checkpoint); :mod:`mrpp_agents.bc.config` the settings (:class:`TrainConfig`,
:class:`ModelSpec`), :mod:`mrpp_agents.bc.steps` the steps, epochs and offline
metrics (:class:`StepRuntime`, :func:`train_epoch`, :func:`split_metrics`),
:mod:`mrpp_agents.bc.records` the run directory's records; their names are
re-exported here.
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any, NamedTuple

import torch
from tqdm.auto import tqdm

from mrpp_agents.bc.config import RESUMABLE, ModelSpec, TrainConfig
from mrpp_agents.bc.records import (
    METRICS_FILE,
    TEST_FILE,
    check_same_run,
    data_record,
    metrics_log,
    tensorboard_writer,
    test_record,
)
from mrpp_agents.bc.steps import (
    EpochLoader,
    StepRuntime,
    check_neighbours,
    cudnn_benchmark,
    fit_epoch,
    split_metrics,
)
from mrpp_agents.data.controls import check_shufflable
from mrpp_agents.data.loading import TeamSnapshotDataset, make_loader
from mrpp_agents.nn import PolicyNet
from mrpp_agents.runs.checkpoint import (
    BEST_FILE,
    LAST_FILE,
    PROGRESS_FILE,
    load_state,
    write_json_atomic,
)
from mrpp_agents.runs.rundir import ResumeError, RunDir, deterministic, resume_settings, write_log
from mrpp_agents.runs.runtime import torch_threads

__all__ = [
    "train",
]

# Former private names of this module, still imported from here by
# tests/mrpp_agents/test_train_speed.py and benchmarks/dagger_gain.py.


def _check_control(cfg: TrainConfig, net: PolicyNet, data: Path) -> None:
    """Before a run starts: ``neighbours="shuffled"`` needs a GNN, batches of at least
    ``hops + 1`` teams and splits of at least ``hops + 1`` worlds
    (:func:`mrpp_agents.data.controls.check_shufflable`)."""
    if cfg.neighbours == "own":
        return
    check_neighbours(cfg.neighbours, net)
    if cfg.batch_size < net.hops + 1:
        raise ValueError(
            f"TrainConfig.batch_size={cfg.batch_size} is below hops + 1 = {net.hops + 1}: "
            "neighbours='shuffled' needs that many team snapshots per batch"
        )
    for split in ("train", "val", "test"):
        check_shufflable(TeamSnapshotDataset(data, split), net.hops)


class _Resume(NamedTuple):
    """The stored run config and the settings a resume changed."""

    stored: dict[str, Any]
    changed: dict[str, list[Any]]


def train(
    model: str,
    data: str | os.PathLike,
    out: str | os.PathLike,
    hops: int | None = 2,
    config: TrainConfig | Mapping[str, Any] | None = None,
    model_options: dict[str, Any] | None = None,
    resume: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Train ``model`` on data set folder ``data`` into run directory ``out``.

    Args:
        model: network name (:data:`mrpp_agents.nn.NETWORKS`).
        data: data set folder (:func:`mrpp_env.datasets.generate_dataset`).
        out: run directory (created; must not hold a run unless ``resume``).
        hops: interaction layers (``None``: 2 for a new run, the stored value on resume).
        config: optimisation settings. New run: a :class:`TrainConfig`, a mapping of
            its fields, or ``None`` (paper defaults). Resume: ``None`` keeps the stored
            settings, a mapping changes only the fields it names, a
            :class:`TrainConfig` is compared field by field (module docstring).
        model_options: extra :class:`PolicyNet` options (e.g. ``edge_basis``); on
            resume ``None`` means the stored ones.
        resume: continue the run in ``out`` from its ``last.pt``.
        progress: show a tqdm bar.

    Returns:
        The test metrics of the best checkpoint (also in ``test_metrics.json``).

    Raises:
        CheckpointError: ``out`` holds a run and ``resume`` is false, or it has
            nothing to resume; ResumeError (a subclass) for a change a resume cannot
            honour.
    """
    run = RunDir(out)
    if resume:
        run.check_resumable()
        stored = run.read_config()
        # a config written before a layer option existed means that version's value
        stored["model"] = PolicyNet.from_config(stored["model"]).config()
        spec = ModelSpec.resumed(model, hops, model_options, stored["model"])
        cfg, changed = resume_settings(
            TrainConfig.from_json(stored["training"]), config, RESUMABLE, run.config_path
        )
        resumed: _Resume | None = _Resume(stored, changed)
    else:
        run.check_new()
        spec = ModelSpec(model, 2 if hops is None else hops, model_options or {})
        cfg = TrainConfig(**config) if isinstance(config, Mapping) else config or TrainConfig()
        resumed = None
    with (
        deterministic(cfg.device),
        cudnn_benchmark(torch.device(cfg.device)),
        torch_threads(cfg.threads or None),  # 0: leave torch's setting
    ):
        return _train(spec, Path(data), run, cfg, resumed, progress)


def _train(
    spec: ModelSpec,
    data: Path,
    run: RunDir,
    cfg: TrainConfig,
    resumed: _Resume | None,
    progress: bool,
) -> dict[str, Any]:
    # ---------------------------------------------------------------- 1. data, network
    device = torch.device(cfg.device)
    train_set = TeamSnapshotDataset(data, "train")
    torch.manual_seed(cfg.seed)
    net = spec.build(train_set.config).to(device)
    _check_control(cfg, net, data)
    run_config = {"model": net.config(), "training": asdict(cfg), "data": data_record(data)}

    # ---------------------------------------------------------------- 2. optimiser state
    runtime = StepRuntime(net, cfg, device)
    optimizer = torch.optim.Adam(
        net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, foreach=True
    )
    scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(optimizer)

    def state(epoch: int, best: float, best_epoch: int | None) -> dict[str, Any]:
        """``last.pt``: everything a resume needs (tensors and plain values only)."""
        return {
            "model": net.state_dict(),
            "optimizer": optimizer.state_dict(),
            "scheduler": scheduler.state_dict(),
            "epoch": epoch,
            "best_val_accuracy": best,
            "best_epoch": best_epoch,
            "torch_rng": torch.get_rng_state(),
        }

    if resumed is None:
        start_epoch, best_accuracy, best_epoch = 0, -1.0, None
        run.start(run_config, state(0, best_accuracy, best_epoch))
        write_log(run.file(METRICS_FILE), metrics_log([], None))  # the header
    else:
        changed = {**resumed.changed, **check_same_run(resumed.stored, run_config, run)}
        last = run.load(LAST_FILE, device)
        load_state(net, last["model"], run.file(LAST_FILE))
        optimizer.load_state_dict(last["optimizer"])
        scheduler.load_state_dict(last["scheduler"])
        start_epoch = int(last["epoch"])
        best_accuracy = float(last["best_val_accuracy"])
        best_epoch = last.get("best_epoch")
        torch.set_rng_state(last["torch_rng"])
        if run.restore_views(last) is None:  # an older version's last.pt: cut the log
            write_log(run.file(METRICS_FILE), metrics_log([], start_epoch))
        if cfg.epochs < start_epoch:
            raise ResumeError(
                f"{run.config_path}: epochs={cfg.epochs}, but {start_epoch} epochs are already "
                "done; give a total of at least that many"
            )
        run.record_resume({**resumed.stored, **run_config}, {"epoch": start_epoch}, changed)
    pinned = device.type == "cuda"
    val_loader = make_loader(data, "val", batch_size=64, shuffle=False, pin_memory=pinned)
    epochs = EpochLoader(train_set, cfg, net.hops)
    writer = tensorboard_writer(run)

    # ---------------------------------------------------------------- 3. the epochs
    bar = tqdm(
        total=cfg.epochs * cfg.iterations,
        initial=start_epoch * cfg.iterations,
        desc=f"train {spec.name} h{net.hops}",
        unit="it",
        disable=not progress,
    )
    for epoch in range(start_epoch, cfg.epochs):
        started = time.perf_counter()
        fit = fit_epoch(net, optimizer, epochs.epoch(epoch), device, bar, runtime)
        val = split_metrics(net, val_loader, device, cfg.neighbours)
        scheduler.step(val["loss"])
        row = {
            "epoch": epoch + 1,
            "step": (epoch + 1) * cfg.iterations,
            "lr": optimizer.param_groups[0]["lr"],
            "train_loss": fit["loss"],
            "train_accuracy": fit["accuracy"],
            "val_loss": val["loss"],
            "val_accuracy": val["accuracy"],
            "seconds": time.perf_counter() - started,
        }
        bar.set_postfix(val_acc=f"{val['accuracy']:.3f}", loss=f"{row['train_loss']:.3f}")
        if writer is not None:
            for key in ("lr", "train_loss", "train_accuracy", "val_loss", "val_accuracy"):
                writer.add_scalar(key, row[key], row["step"])
            writer.flush()
        best = val["accuracy"] > best_accuracy
        if best:
            best_accuracy, best_epoch = val["accuracy"], epoch + 1
        progress_record = {
            "epoch": epoch + 1,
            "best_epoch": best_epoch,
            "best_val_accuracy": best_accuracy,
        }
        run.commit(  # last.pt, then metrics.csv, best.pt, progress.json (mrpp_agents.runs.rundir)
            state(epoch + 1, best_accuracy, best_epoch),
            {
                "best": net.state_dict() if best else None,
                "logs": {METRICS_FILE: metrics_log([row], epoch)},
                "json": {PROGRESS_FILE: progress_record},
            },
        )
    bar.close()
    if writer is not None:
        writer.close()

    # ---------------------------------------------------------------- 4. test the best
    load_state(net, run.load(BEST_FILE, device), run.file(BEST_FILE))
    test_loader = make_loader(data, "test", batch_size=64, shuffle=False, pin_memory=pinned)
    test = split_metrics(net, test_loader, device, cfg.neighbours)
    result = test_record(test, best_accuracy, spec, net.num_parameters(), cfg.seed)
    write_json_atomic(result, run.file(TEST_FILE))
    return result
