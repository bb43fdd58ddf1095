"""The steps and epochs of behaviour cloning, and the offline metrics of a split.

* :class:`StepRuntime` — how the optimizer steps run (memory format, ``torch.compile``,
  autocast with a gradient scaler), :func:`cudnn_benchmark` (a run-wide torch setting,
  restored afterwards);
* :func:`epoch_batches` / :class:`EpochLoader` — epoch ``e``'s batches, seeded by
  ``(seed, e)``, from a fresh loader or one persistent loader (the same batches);
* :func:`fit_epoch` / :func:`train_epoch` — one epoch of cross-entropy steps;
* :func:`split_metrics` — mean loss, accuracy, tie-aware accuracy and regret of a split;
* :func:`neighbour_batches` / :func:`check_neighbours` — the batches under
  ``TrainConfig.neighbours`` (``"shuffled"``: the control of
  :mod:`mrpp_agents.data.controls`, applied to every batch of training, validation and
  test before it goes to the device, so :func:`forward` itself is unchanged).

The protocol (data order, speed settings, accuracy) is documented in
:mod:`mrpp_agents.bc.train`, which runs these and re-exports their names.
"""

from __future__ import annotations

import contextlib
import os
import warnings
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import replace

import torch
import torch.nn.functional as F

from mrpp_agents.bc.config import TrainConfig
from mrpp_agents.data.batching import TeamBatch
from mrpp_agents.data.controls import shuffled_batches
from mrpp_agents.data.loading import MultiRootDataset, TeamSnapshotDataset, make_loader
from mrpp_agents.nn import PolicyNet
from mrpp_agents.runs.runtime import cpu_has_native_bfloat16
from mrpp_env.action_metrics import METRICS, Predictions

__all__ = [
    "EpochLoader",
    "StepRuntime",
    "check_neighbours",
    "cudnn_benchmark",
    "epoch_batches",
    "split_metrics",
    "fit_epoch",
    "forward",
    "neighbour_batches",
    "train_epoch",
]


def forward(net: PolicyNet, batch: TeamBatch) -> torch.Tensor:
    """(sum K, n_actions) logits of ``net`` for the robots of ``batch``."""
    return net(batch.local_map, batch.edge_index, batch.edge_attr)


def check_neighbours(neighbours: str, net: PolicyNet) -> None:
    """``neighbours="shuffled"`` needs a network with interaction layers.

    Raises:
        ValueError: naming the model, for ``"shuffled"`` and a network without
            neighbours (the CNN).
    """
    if neighbours == "shuffled" and net.hops < 1:
        raise ValueError(
            f"TrainConfig.neighbours='shuffled' needs a GNN: model {net.name!r} has no "
            "neighbours to shuffle"
        )


def neighbour_batches(
    batches: Iterable[TeamBatch], neighbours: str, hops: int
) -> Iterable[TeamBatch]:
    """The batches a step or a split metric sees under ``neighbours``: ``batches``
    themselves for ``"own"``; for ``"shuffled"`` each with its senders remapped and a
    batch that cannot be remapped leak-free folded into its neighbour
    (:func:`mrpp_agents.data.controls.shuffled_batches`; ``hops``: the network's)."""
    if neighbours == "own":
        return batches
    if neighbours != "shuffled":
        raise ValueError(f"neighbours must be 'own' or 'shuffled', got {neighbours!r}")
    return shuffled_batches(batches, hops)


def _channels_last(net: torch.nn.Module) -> bool:
    """Whether ``net``'s first convolution is stored channels-last (then its input is
    converted too; a mixed layout would make oneDNN convert at every layer)."""
    conv = next((m for m in net.modules() if isinstance(m, torch.nn.Conv2d)), None)
    return conv is not None and conv.weight.is_contiguous(memory_format=torch.channels_last)


def _on_device(batch: TeamBatch, device: torch.device, channels_last: bool) -> TeamBatch:
    """``batch`` on ``device`` (non-blocking from pinned memory on CUDA), its maps in the
    network's memory format."""
    batch = batch.to(device, non_blocking=device.type == "cuda")
    if channels_last:
        batch = replace(
            batch, local_map=batch.local_map.contiguous(memory_format=torch.channels_last)
        )
    return batch


class StepRuntime:
    """How the training steps of ``net`` under ``cfg`` run (:mod:`mrpp_agents.bc.train`,
    *Speed*): the network in its memory format (``net`` is converted in place), the
    (compiled) forward, autocast (float16 with a gradient scaler on CUDA, bfloat16
    elsewhere). ``benchmarks/policy_speed.py`` times its steps. ``cfg.threads`` is
    applied by :func:`mrpp_agents.bc.train.train`
    (:func:`mrpp_agents.runs.runtime.torch_threads`), not here."""

    def __init__(self, net: PolicyNet, cfg: TrainConfig, device: torch.device) -> None:
        self.device = device
        self.channels_last = cfg.channels_last
        if cfg.channels_last:
            net.to(memory_format=torch.channels_last)
        self.forward = torch.compile(net) if cfg.compile else net
        self.amp = cfg.amp
        cuda = device.type == "cuda"
        self.amp_dtype = torch.float16 if cuda else torch.bfloat16
        if cfg.amp and device.type == "cpu" and not cpu_has_native_bfloat16():
            warnings.warn(
                "TrainConfig.amp=True on a CPU without native bfloat16 (no AVX512-BF16 or "
                "AMX): autocast is emulated and much slower here (measured 13x on an "
                "AVX2-only CPU); use amp=False (--amp off)",
                RuntimeWarning,
                stacklevel=2,
            )
        self.scaler = torch.amp.GradScaler("cuda", enabled=cfg.amp and cuda)

    def batch(self, batch: TeamBatch) -> TeamBatch:
        """``batch`` on the device, its maps in the network's memory format."""
        return _on_device(batch, self.device, self.channels_last)

    def logits(self, batch: TeamBatch) -> torch.Tensor:
        """(sum K, n_actions) float32 logits."""
        with torch.autocast(self.device.type, dtype=self.amp_dtype, enabled=self.amp):
            logits = forward(self.forward, batch)
        return logits.float()

    def step(self, optimizer: torch.optim.Optimizer, loss: torch.Tensor) -> None:
        """Backward pass of ``loss`` (scaled under CUDA autocast) and one optimizer step."""
        optimizer.zero_grad(set_to_none=True)
        self.scaler.scale(loss).backward()
        self.scaler.step(optimizer)
        self.scaler.update()


@contextlib.contextmanager
def cudnn_benchmark(device: torch.device) -> Iterator[None]:
    """``torch.backends.cudnn.benchmark = True`` on CUDA (the batch shapes repeat), restored."""
    previous = torch.backends.cudnn.benchmark
    torch.backends.cudnn.benchmark = previous or device.type == "cuda"
    try:
        yield
    finally:
        torch.backends.cudnn.benchmark = previous


@torch.no_grad()
def split_metrics(
    net: PolicyNet, loader, device: str | torch.device, neighbours: str = "own"
) -> dict[str, float]:
    """Mean cross-entropy, accuracy, tie-aware accuracy (within 2 cm) and regret (metres)
    over every live robot of ``loader``'s split (:mod:`mrpp_env.action_metrics`), with
    the messages of ``neighbours`` (:func:`neighbour_batches`)."""
    check_neighbours(neighbours, net)
    net.eval()
    device = torch.device(device)
    channels_last = _channels_last(net)
    loss_sum, total = 0.0, 0
    sums = dict.fromkeys(METRICS, 0.0)
    for batch in neighbour_batches(loader, neighbours, net.hops):
        batch = _on_device(batch, device, channels_last)
        logits = forward(net, batch)
        loss_sum += float(F.cross_entropy(logits, batch.labels, reduction="sum"))
        scored = Predictions(
            actions=logits.argmax(dim=1).cpu().numpy(),
            labels=batch.labels.cpu().numpy(),
            costs=batch.costs.cpu().numpy(),
            worlds=batch.worlds[batch.batch].cpu().numpy(),
        )
        for name, values in scored.per_robot().items():
            sums[name] += float(values.sum())
        total += int(batch.labels.numel())
    if total == 0:
        return {"loss": float("nan"), **dict.fromkeys(METRICS, float("nan")), "robots": 0}
    return {"loss": loss_sum / total, **{k: v / total for k, v in sums.items()}, "robots": total}


def _epoch_seed(cfg: TrainConfig, epoch: int) -> int:
    return cfg.seed * 1_000_003 + epoch


def _cycle(loader, iterations: int, neighbours: str = "own", hops: int = 0):
    """``iterations`` batches of ``loader`` (each pass through
    :func:`neighbour_batches`), starting new passes as needed."""
    produced = 0
    while True:
        for batch in neighbour_batches(loader, neighbours, hops):
            yield batch
            produced += 1
            if produced == iterations:
                return


def epoch_batches(dataset: TeamSnapshotDataset, cfg: TrainConfig, epoch: int, hops: int = 0):
    """The ``cfg.iterations`` batches of ``epoch`` from a fresh loader seeded by
    ``(seed, epoch)`` (:mod:`mrpp_agents.bc.train`, *Epochs
    and data order*), under ``cfg.neighbours`` for a network of ``hops`` layers."""
    loader = make_loader(
        dataset,
        batch_size=cfg.batch_size,
        shuffle=True,
        num_workers=cfg.num_workers,
        seed=_epoch_seed(cfg, epoch),
        persistent_workers=False,
        pin_memory=cfg.device.startswith("cuda"),
        augment=cfg.augment,
    )
    return _cycle(loader, cfg.iterations, cfg.neighbours, hops)


class EpochLoader:
    """One loader for every epoch (persistent workers when ``num_workers > 0``); epoch
    ``e``'s batches equal :func:`epoch_batches` ``(dataset, cfg, e)``: the sampler's
    generator is re-seeded to the fresh loader's seed at the start of each epoch
    (``hops``: the network's, for ``cfg.neighbours``)."""

    def __init__(self, dataset: TeamSnapshotDataset, cfg: TrainConfig, hops: int = 0) -> None:
        self.cfg = cfg
        self.hops = hops
        self.loader = make_loader(
            dataset,
            batch_size=cfg.batch_size,
            shuffle=True,
            num_workers=cfg.num_workers,
            seed=_epoch_seed(cfg, 0),
            pin_memory=cfg.device.startswith("cuda"),
            augment=cfg.augment,
        )

    def epoch(self, epoch: int):
        self.loader.sampler.generator.manual_seed(_epoch_seed(self.cfg, epoch))
        return _cycle(self.loader, self.cfg.iterations, self.cfg.neighbours, self.hops)


def train_epoch(
    net: PolicyNet,
    optimizer: torch.optim.Optimizer,
    data: str | os.PathLike | Sequence[str | os.PathLike] | TeamSnapshotDataset | MultiRootDataset,
    cfg: TrainConfig,
    epoch: int,
    device: str | torch.device = "cpu",
    bar=None,
) -> dict[str, float]:
    """One epoch of behaviour cloning, exactly as :func:`mrpp_agents.bc.train.train` runs it.

    ``cfg.iterations`` cross-entropy steps (batches of ``cfg.batch_size`` team
    snapshots, every live robot's label) on the *training split* of ``data``, in the
    order seeded by ``(cfg.seed, epoch)`` (:mod:`mrpp_agents.bc.train`, "Epochs and data
    order"); ``cfg``'s other fields are not read (the optimizer is the caller's).

    Args:
        net: the network (put in train mode).
        optimizer: its optimizer (stepped ``cfg.iterations`` times).
        data: a data set folder; a sequence of folders, whose training splits are
            trained on together, uniformly over all their snapshots
            (:class:`~mrpp_agents.data.loading.MultiRootDataset`); or such a dataset object.
        cfg: ``iterations``, ``batch_size``, ``seed``, ``num_workers``, ``augment``,
            ``neighbours``.
        epoch: the epoch number (the data order).
        device: where the batches go (the network's device).
        bar: optional tqdm bar, advanced once per step.

    Returns:
        ``{"loss", "accuracy"}``: means over the epoch's live robots.
    """
    if isinstance(data, (str, os.PathLike)):
        data = TeamSnapshotDataset(data, "train")
    elif not isinstance(data, (TeamSnapshotDataset, MultiRootDataset)):
        data = MultiRootDataset(list(data), "train")
    if data.split != "train":
        raise ValueError(f"train_epoch trains on a train split, got a {data.split!r} dataset")
    check_neighbours(cfg.neighbours, net)
    batches = epoch_batches(data, cfg, epoch, net.hops)
    return fit_epoch(net, optimizer, batches, torch.device(device), bar)


def fit_epoch(
    net: PolicyNet,
    optimizer,
    batches,
    device: torch.device,
    bar,
    runtime: StepRuntime | None = None,
) -> dict[str, float]:
    """One epoch of cross-entropy steps; mean loss and accuracy over its live robots.
    ``runtime``: how the steps run (default: plain float32 steps of ``net`` as it is)."""
    net.train()
    if runtime is None:
        runtime = StepRuntime(net, TrainConfig(device=str(device), channels_last=False), device)
    loss_sum, correct, total = 0.0, 0, 0
    for batch in batches:
        batch = runtime.batch(batch)
        logits = runtime.logits(batch)
        loss = F.cross_entropy(logits, batch.labels)
        runtime.step(optimizer, loss)
        n = int(batch.labels.numel())
        loss_sum += loss.item() * n
        correct += int((logits.detach().argmax(dim=1) == batch.labels).sum())
        total += n
        if bar is not None:
            bar.update(1)
    return {"loss": loss_sum / max(1, total), "accuracy": correct / max(1, total)}
