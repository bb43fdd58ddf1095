"""Behaviour cloning of a :class:`mrpp_agents.nn.PolicyNet` on an expert data set.

Protocol (the paper's defaults): Adam (lr 1e-3, weight decay 1e-4), batches of 16 team
snapshots, cross-entropy on the expert label of every live robot, ``ReduceLROnPlateau``
on the validation loss (torch's defaults: factor 0.1, patience 10 epochs), ``epochs`` ×
``iterations`` optimizer steps (paper: 100 × 1000); the checkpoint with the best
validation accuracy is kept and its test accuracy written to the run directory.

Epochs and data order
    Epoch ``e`` draws ``iterations`` batches from shuffled passes over the training
    split whose order is seeded by ``(seed, e)`` (:func:`mrpp_agents.data.make_loader`),
    continuing into a new pass when one ends. So a resumed run (``resume=True``)
    restarts at the first unfinished epoch with exactly the data it would have seen,
    and the same seed gives the same run on CPU (``torch.use_deterministic_algorithms``
    is switched on for CPU runs and restored afterwards), whatever the number of loader workers.
Accuracy
    Correct predictions / all live robots of a split (DESIGN.md §7), network in eval
    mode.

Run directory layout: :mod:`mrpp_agents.checkpoint`.
"""

from __future__ import annotations

import csv
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from tqdm.auto import tqdm

from mrpp_agents.checkpoint import (
    BEST_FILE,
    CHECKPOINT_FORMAT,
    CONFIG_FILE,
    LAST_FILE,
    CheckpointError,
    load_safely,
    load_state,
    read_run_config,
    save_atomic,
    write_json_atomic,
)
from mrpp_agents.data import TeamBatch, TeamSnapshotDataset, make_loader
from mrpp_agents.nn import PolicyNet
from mrpp_env.validation import check_float, check_int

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


_OWNER = "TrainConfig"


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters of one behaviour-cloning run (paper defaults)."""

    epochs: int = 100
    iterations: int = 1000
    batch_size: int = 16
    lr: float = 1e-3
    weight_decay: float = 1e-4
    seed: int = 0
    num_workers: int = 0
    device: str = "cpu"

    def __post_init__(self) -> None:
        for name in ("epochs", "iterations", "batch_size"):
            check_int(_OWNER, name, getattr(self, name), 1)
        for name in ("lr", "weight_decay"):
            check_float(_OWNER, name, getattr(self, name), strict=False)
        check_int(_OWNER, "seed", self.seed, 0)
        check_int(_OWNER, "num_workers", self.num_workers, 0)
        if self.device.startswith("cuda") and not torch.cuda.is_available():
            raise ValueError(f"TrainConfig.device={self.device!r} but CUDA is not available")


def _forward(net: PolicyNet, batch: TeamBatch) -> torch.Tensor:
    return net(batch.local_map, batch.edge_index, batch.edge_attr)


@torch.no_grad()
def evaluate(net: PolicyNet, loader, device: str | torch.device) -> dict[str, float]:
    """Mean cross-entropy and accuracy over every live robot of ``loader``'s split."""
    net.eval()
    loss_sum, correct, total = 0.0, 0, 0
    for batch in loader:
        batch = batch.to(device)
        logits = _forward(net, batch)
        loss_sum += float(F.cross_entropy(logits, batch.labels, reduction="sum"))
        correct += int((logits.argmax(dim=1) == batch.labels).sum())
        total += int(batch.labels.numel())
    if total == 0:
        return {"loss": float("nan"), "accuracy": float("nan"), "robots": 0}
    return {"loss": loss_sum / total, "accuracy": correct / total, "robots": total}


def _epoch_batches(dataset: TeamSnapshotDataset, cfg: TrainConfig, epoch: int):
    loader = make_loader(
        dataset,
        batch_size=cfg.batch_size,
        shuffle=True,
        num_workers=cfg.num_workers,
        seed=cfg.seed * 1_000_003 + epoch,
        persistent_workers=False,
    )
    produced = 0
    while True:
        for batch in loader:
            yield batch
            produced += 1
            if produced == cfg.iterations:
                return


def train(
    model: str,
    data: str | os.PathLike,
    out: str | os.PathLike,
    hops: int = 2,
    config: TrainConfig | None = None,
    model_options: dict[str, Any] | None = None,
    resume: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Train ``model`` on data set folder ``data`` into run directory ``out``.

    Args:
        model: network name (:data:`mrpp_agents.nn.NETWORKS`).
        data: data set folder (:func:`mrpp_env.datasets.generate_dataset`).
        out: run directory (created).
        hops: interaction layers.
        config: optimisation settings (paper defaults).
        model_options: extra :class:`PolicyNet` options (e.g. ``edge_basis``).
        resume: continue the run in ``out`` from its ``last.pt``.
        progress: show a tqdm bar.

    Returns:
        The test metrics of the best checkpoint (also in ``test_metrics.json``).
    """
    cfg = config or TrainConfig()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    device = torch.device(cfg.device)
    previous = torch.are_deterministic_algorithms_enabled()
    torch.use_deterministic_algorithms(device.type == "cpu" or previous)
    try:
        return _train(model, data, out, hops, cfg, device, model_options, resume, progress)
    finally:
        torch.use_deterministic_algorithms(previous)


def _train(
    model: str,
    data: str | os.PathLike,
    out: Path,
    hops: int,
    cfg: TrainConfig,
    device: torch.device,
    model_options: dict[str, Any] | None,
    resume: bool,
    progress: bool,
) -> dict[str, Any]:
    train_set = TeamSnapshotDataset(data, "train")
    env_cfg = train_set.config
    torch.manual_seed(cfg.seed)
    net = PolicyNet(
        model,
        hops=hops,
        map_size=env_cfg.local_map_size,
        n_actions=env_cfg.n_actions,
        r_com=env_cfg.r_com,
        **(model_options or {}),
    ).to(device)
    run_config = {
        "format": CHECKPOINT_FORMAT,
        "model": net.config(),
        "training": asdict(cfg),
        "data": {"root": str(Path(data).resolve()), "dataset": _dataset_name(train_set)},
    }
    optimizer = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(optimizer)
    start_epoch, best_accuracy = 0, -1.0
    if resume and (out / LAST_FILE).exists():
        if read_run_config(out)["model"] != run_config["model"]:
            raise CheckpointError(f"{out / CONFIG_FILE}: the run was started with another model")
        state = load_safely(out / LAST_FILE, device)
        load_state(net, state["model"], out / LAST_FILE)
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        start_epoch = int(state["epoch"])
        best_accuracy = float(state["best_val_accuracy"])
        torch.set_rng_state(state["torch_rng"])
    elif resume:
        raise CheckpointError(f"{out / LAST_FILE}: nothing to resume")
    write_json_atomic(run_config, out / CONFIG_FILE)
    val_loader = make_loader(data, "val", batch_size=64, shuffle=False)
    writer = _tensorboard(out)
    metrics_path = out / "metrics.csv"
    if start_epoch == 0:
        with open(metrics_path, "w", newline="") as f:
            csv.writer(f).writerow(METRIC_FIELDS)

    bar = tqdm(
        total=cfg.epochs * cfg.iterations,
        initial=start_epoch * cfg.iterations,
        desc=f"train {model} h{hops}",
        unit="it",
        disable=not progress,
    )
    for epoch in range(start_epoch, cfg.epochs):
        started = time.perf_counter()
        net.train()
        loss_sum, correct, total = 0.0, 0, 0
        for batch in _epoch_batches(train_set, cfg, epoch):
            batch = batch.to(device)
            logits = _forward(net, batch)
            loss = F.cross_entropy(logits, batch.labels)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            n = int(batch.labels.numel())
            loss_sum += loss.item() * n
            correct += int((logits.detach().argmax(dim=1) == batch.labels).sum())
            total += n
            bar.update(1)
        val = evaluate(net, val_loader, device)
        scheduler.step(val["loss"])
        row = {
            "epoch": epoch + 1,
            "step": (epoch + 1) * cfg.iterations,
            "lr": optimizer.param_groups[0]["lr"],
            "train_loss": loss_sum / max(1, total),
            "train_accuracy": correct / max(1, total),
            "val_loss": val["loss"],
            "val_accuracy": val["accuracy"],
            "seconds": time.perf_counter() - started,
        }
        bar.set_postfix(val_acc=f"{val['accuracy']:.3f}", loss=f"{row['train_loss']:.3f}")
        with open(metrics_path, "a", newline="") as f:
            csv.writer(f).writerow([row[k] for k in METRIC_FIELDS])
        if writer is not None:
            for key in ("lr", "train_loss", "train_accuracy", "val_loss", "val_accuracy"):
                writer.add_scalar(key, row[key], row["step"])
            writer.flush()
        if val["accuracy"] > best_accuracy:
            best_accuracy = val["accuracy"]
            save_atomic(net.state_dict(), out / BEST_FILE)
        save_atomic(
            {
                "model": net.state_dict(),
                "optimizer": optimizer.state_dict(),
                "scheduler": scheduler.state_dict(),
                "epoch": epoch + 1,
                "best_val_accuracy": best_accuracy,
                "torch_rng": torch.get_rng_state(),
            },
            out / LAST_FILE,
        )
    bar.close()
    if writer is not None:
        writer.close()
    load_state(net, load_safely(out / BEST_FILE, device), out / BEST_FILE)
    test = evaluate(net, make_loader(data, "test", batch_size=64, shuffle=False), device)
    result = {
        "test_accuracy": test["accuracy"],
        "test_loss": test["loss"],
        "test_robots": test["robots"],
        "best_val_accuracy": best_accuracy,
        "model": model,
        "hops": hops,
        "parameters": net.num_parameters(),
        "seed": cfg.seed,
    }
    write_json_atomic(result, out / "test_metrics.json")
    return result


def _dataset_name(dataset: TeamSnapshotDataset) -> str:
    from mrpp_env.datasets import DatasetReader

    return str(DatasetReader(dataset.root).manifest["dataset"])


def _tensorboard(out: Path):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is optional: metrics.csv has the same numbers
        return None
    return SummaryWriter(str(out / "tensorboard"))
