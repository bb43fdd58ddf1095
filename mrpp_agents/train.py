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
Resume
    ``resume=True`` continues the run in ``out`` from its ``last.pt`` with the stored
    settings (:mod:`mrpp_agents.rundir`). ``config`` is then ``None`` (keep them), a
    mapping of the fields to change, or a whole :class:`TrainConfig` compared field by
    field. A resume honours (:data:`RESUMABLE`) ``epochs`` (a new total, not below the
    epochs done), ``num_workers`` (the data order does not depend on it) and ``device``
    (recorded; a change of device is not bit-reproducible); it refuses every other
    change (``lr``, ``batch_size``, ``iterations``, ``weight_decay``, ``seed``), a
    different network (name, hops, options) and a different data set (name, or the
    manifest's SHA-256 when recorded) with :class:`~mrpp_agents.rundir.ResumeError`.
    A moved data set folder (same manifest) is fine and recorded.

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

Run directory layout: :mod:`mrpp_agents.checkpoint`; lifecycle: :mod:`mrpp_agents.rundir`.
"""

from __future__ import annotations

import contextlib
import csv
import os
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, NamedTuple

import torch
import torch.nn.functional as F
from tqdm.auto import tqdm

from mrpp_agents.checkpoint import BEST_FILE, LAST_FILE, load_state, sha256_file, write_json_atomic
from mrpp_agents.data import MultiRootDataset, TeamBatch, TeamSnapshotDataset, make_loader
from mrpp_agents.nn import PolicyNet
from mrpp_agents.rundir import ResumeError, RunDir, deterministic, resume_settings
from mrpp_env.action_metrics import METRICS, Predictions
from mrpp_env.config import EnvConfig
from mrpp_env.validation import check_bool, check_float, check_int, from_fields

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

_OWNER = "TrainConfig"


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters of one behaviour-cloning run (paper defaults).

    ``channels_last``, ``threads``, ``compile`` and ``amp`` only change how the steps run
    (module docstring, *Speed*): ``threads`` and ``compile`` give the same results up to
    float rounding; ``channels_last`` (CPU BatchNorm's precision drops to ~1e-4) and
    ``amp`` (float16 autocast on CUDA, bfloat16 on CPU) trade precision for speed, so
    they are off by default.
    """

    epochs: int = 100
    iterations: int = 1000
    batch_size: int = 16
    lr: float = 1e-3
    weight_decay: float = 1e-4
    seed: int = 0
    num_workers: int = 0
    device: str = "cpu"
    channels_last: bool = False
    threads: int = 0
    compile: bool = False
    amp: bool = False

    def __post_init__(self) -> None:
        for name in ("epochs", "iterations", "batch_size"):
            check_int(_OWNER, name, getattr(self, name), 1)
        for name in ("lr", "weight_decay"):
            check_float(_OWNER, name, getattr(self, name), strict=False)
        check_int(_OWNER, "seed", self.seed, 0)
        check_int(_OWNER, "num_workers", self.num_workers, 0)
        check_int(_OWNER, "threads", self.threads, 0)
        for name in ("channels_last", "compile", "amp"):
            check_bool(_OWNER, name, getattr(self, name))
        if self.device.startswith("cuda") and not torch.cuda.is_available():
            raise ValueError(f"TrainConfig.device={self.device!r} but CUDA is not available")

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> TrainConfig:
        """From ``config.json``'s ``"training"`` (unknown keys are an error; fields the
        file predates take their defaults)."""
        return from_fields(cls, data)


RESUMABLE: dict[str, str] = {
    "epochs": "a new total number of epochs; training continues up to it",
    "num_workers": "loader processes; the data order does not depend on them",
    "device": "where the resumed run computes (recorded; not bit-reproducible across devices)",
    "compile": "torch.compile of the network (same results up to float rounding)",
    "threads": "torch threads of the run (same results up to float rounding)",
}
"""The :class:`TrainConfig` fields a resume may change, and what that means."""


_ENV_DERIVED = ("name", "hops", "map_size", "n_actions", "r_com")
"""Keys of :meth:`PolicyNet.config` that are not options (set from the data set)."""


@dataclass(frozen=True)
class ModelSpec:
    """Which network a run trains: ``name`` (:data:`mrpp_agents.nn.NETWORKS`), ``hops``
    and extra :class:`PolicyNet` ``options`` (a mapping, stored as sorted pairs)."""

    name: str
    hops: int = 2
    options: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        options = self.options.items() if isinstance(self.options, Mapping) else self.options
        object.__setattr__(self, "options", tuple(sorted((str(k), v) for k, v in options)))

    @classmethod
    def resumed(
        cls,
        name: str,
        hops: int | None,
        options: Mapping[str, Any] | None,
        stored: Mapping[str, Any],
    ) -> ModelSpec:
        """The spec of a resume: ``hops`` / ``options`` given as ``None`` are the stored
        network's (``stored`` = ``config.json``'s ``"model"``); given ones are kept
        (and compared with the stored network by :func:`train`)."""
        if options is None:
            options = {k: v for k, v in stored.items() if k not in _ENV_DERIVED}
        return cls(name, stored.get("hops", 2) if hops is None else hops, options)

    def build(self, env: EnvConfig) -> PolicyNet:
        """The network for observations of ``env`` (map size, actions, r_com)."""
        return PolicyNet(
            self.name,
            hops=self.hops,
            map_size=env.local_map_size,
            n_actions=env.n_actions,
            r_com=env.r_com,
            **dict(self.options),
        )


def _forward(net: PolicyNet, batch: TeamBatch) -> torch.Tensor:
    return net(batch.local_map, batch.edge_index, batch.edge_attr)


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
    """How the training steps of ``net`` under ``cfg`` run (module docstring, *Speed*):
    the network in its memory format (``net`` is converted in place), the (compiled)
    forward, autocast (float16 with a gradient scaler on CUDA, bfloat16 elsewhere).
    ``benchmarks/policy_speed.py`` times its steps. ``cfg.threads`` is applied by
    :func:`train`, not here."""

    def __init__(self, net: PolicyNet, cfg: TrainConfig, device: torch.device) -> None:
        self.device = device
        self.channels_last = cfg.channels_last
        if cfg.channels_last:
            net.to(memory_format=torch.channels_last)
        self.forward = torch.compile(net) if cfg.compile else net
        self.amp = cfg.amp
        cuda = device.type == "cuda"
        self.amp_dtype = torch.float16 if cuda else torch.bfloat16
        self.scaler = torch.amp.GradScaler("cuda", enabled=cfg.amp and cuda)

    def batch(self, batch: TeamBatch) -> TeamBatch:
        """``batch`` on the device, its maps in the network's memory format."""
        return _on_device(batch, self.device, self.channels_last)

    def logits(self, batch: TeamBatch) -> torch.Tensor:
        """(sum K, n_actions) float32 logits."""
        with torch.autocast(self.device.type, dtype=self.amp_dtype, enabled=self.amp):
            logits = _forward(self.forward, batch)
        return logits.float()

    def step(self, optimizer: torch.optim.Optimizer, loss: torch.Tensor) -> None:
        """Backward pass of ``loss`` (scaled under CUDA autocast) and one optimizer step."""
        optimizer.zero_grad(set_to_none=True)
        self.scaler.scale(loss).backward()
        self.scaler.step(optimizer)
        self.scaler.update()


@contextlib.contextmanager
def _threads(threads: int) -> Iterator[None]:
    """``torch.set_num_threads(threads)`` for the block (nothing when 0), restored."""
    previous = torch.get_num_threads()
    if threads:
        torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


@contextlib.contextmanager
def _cudnn_benchmark(device: torch.device) -> Iterator[None]:
    """``torch.backends.cudnn.benchmark = True`` on CUDA (the batch shapes repeat), restored."""
    previous = torch.backends.cudnn.benchmark
    torch.backends.cudnn.benchmark = previous or device.type == "cuda"
    try:
        yield
    finally:
        torch.backends.cudnn.benchmark = previous


@torch.no_grad()
def evaluate(net: PolicyNet, loader, device: str | torch.device) -> dict[str, float]:
    """Mean cross-entropy, accuracy, tie-aware accuracy (within 2 cm) and regret (metres)
    over every live robot of ``loader``'s split (:mod:`mrpp_env.action_metrics`)."""
    net.eval()
    device = torch.device(device)
    channels_last = _channels_last(net)
    loss_sum, total = 0.0, 0
    sums = dict.fromkeys(METRICS, 0.0)
    for batch in loader:
        batch = _on_device(batch, device, channels_last)
        logits = _forward(net, batch)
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


def _cycle(loader, iterations: int):
    """``iterations`` batches of ``loader``, starting new passes as needed."""
    produced = 0
    while True:
        for batch in loader:
            yield batch
            produced += 1
            if produced == iterations:
                return


def _epoch_batches(dataset: TeamSnapshotDataset, cfg: TrainConfig, epoch: int):
    """The ``cfg.iterations`` batches of ``epoch`` from a fresh loader seeded by
    ``(seed, epoch)`` (module docstring, *Epochs and data order*)."""
    loader = make_loader(
        dataset,
        batch_size=cfg.batch_size,
        shuffle=True,
        num_workers=cfg.num_workers,
        seed=_epoch_seed(cfg, epoch),
        persistent_workers=False,
        pin_memory=cfg.device.startswith("cuda"),
    )
    return _cycle(loader, cfg.iterations)


class _EpochLoader:
    """One loader for every epoch (persistent workers when ``num_workers > 0``); epoch
    ``e``'s batches equal :func:`_epoch_batches` ``(dataset, cfg, e)``: the sampler's
    generator is re-seeded to the fresh loader's seed at the start of each epoch."""

    def __init__(self, dataset: TeamSnapshotDataset, cfg: TrainConfig) -> None:
        self.cfg = cfg
        self.loader = make_loader(
            dataset,
            batch_size=cfg.batch_size,
            shuffle=True,
            num_workers=cfg.num_workers,
            seed=_epoch_seed(cfg, 0),
            pin_memory=cfg.device.startswith("cuda"),
        )

    def epoch(self, epoch: int):
        self.loader.sampler.generator.manual_seed(_epoch_seed(self.cfg, epoch))
        return _cycle(self.loader, self.cfg.iterations)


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
        _cudnn_benchmark(torch.device(cfg.device)),
        _threads(cfg.threads),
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
    run_config = {"model": net.config(), "training": asdict(cfg), "data": data_record(data)}

    # ---------------------------------------------------------------- 2. optimiser state
    runtime = StepRuntime(net, cfg, device)
    optimizer = torch.optim.Adam(
        net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, foreach=True
    )
    scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(optimizer)

    def state(epoch: int, best: float) -> dict[str, Any]:
        """``last.pt``: everything a resume needs (tensors and plain values only)."""
        return {
            "model": net.state_dict(),
            "optimizer": optimizer.state_dict(),
            "scheduler": scheduler.state_dict(),
            "epoch": epoch,
            "best_val_accuracy": best,
            "torch_rng": torch.get_rng_state(),
        }

    if resumed is None:
        start_epoch, best_accuracy = 0, -1.0
        run.start(run_config, state(0, best_accuracy))
    else:
        changed = {**resumed.changed, **check_same_run(resumed.stored, run_config, run)}
        last = run.load(LAST_FILE, device)
        load_state(net, last["model"], run.file(LAST_FILE))
        optimizer.load_state_dict(last["optimizer"])
        scheduler.load_state_dict(last["scheduler"])
        start_epoch = int(last["epoch"])
        best_accuracy = float(last["best_val_accuracy"])
        torch.set_rng_state(last["torch_rng"])
        if cfg.epochs < start_epoch:
            raise ResumeError(
                f"{run.config_path}: epochs={cfg.epochs}, but {start_epoch} epochs are already "
                "done; give a total of at least that many"
            )
        run.record_resume({**resumed.stored, **run_config}, {"epoch": start_epoch}, changed)
    pinned = device.type == "cuda"
    val_loader = make_loader(data, "val", batch_size=64, shuffle=False, pin_memory=pinned)
    epochs = _EpochLoader(train_set, cfg)
    writer = tensorboard_writer(run)
    metrics = _MetricsCsv(run.file(METRICS_FILE), start_epoch)

    # ---------------------------------------------------------------- 3. the epochs
    bar = tqdm(
        total=cfg.epochs * cfg.iterations,
        initial=start_epoch * cfg.iterations,
        desc=f"train {spec.name} h{spec.hops}",
        unit="it",
        disable=not progress,
    )
    for epoch in range(start_epoch, cfg.epochs):
        started = time.perf_counter()
        fit = _fit_epoch(net, optimizer, epochs.epoch(epoch), device, bar, runtime)
        val = evaluate(net, val_loader, device)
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
        metrics.append(row)
        if writer is not None:
            for key in ("lr", "train_loss", "train_accuracy", "val_loss", "val_accuracy"):
                writer.add_scalar(key, row[key], row["step"])
            writer.flush()
        if val["accuracy"] > best_accuracy:
            best_accuracy = val["accuracy"]
            run.save(BEST_FILE, net.state_dict())
        run.save(LAST_FILE, state(epoch + 1, best_accuracy))
    bar.close()
    if writer is not None:
        writer.close()

    # ---------------------------------------------------------------- 4. test the best
    load_state(net, run.load(BEST_FILE, device), run.file(BEST_FILE))
    test_loader = make_loader(data, "test", batch_size=64, shuffle=False, pin_memory=pinned)
    test = evaluate(net, test_loader, device)
    result = {
        "test_accuracy": test["accuracy"],
        "test_accuracy_2cm": test["accuracy_2cm"],
        "test_regret_m": test["regret_m"],
        "test_loss": test["loss"],
        "test_robots": test["robots"],
        "best_val_accuracy": best_accuracy,
        "model": spec.name,
        "hops": spec.hops,
        "parameters": net.num_parameters(),
        "seed": cfg.seed,
    }
    write_json_atomic(result, run.file(TEST_FILE))
    return result


def train_epoch(
    net: PolicyNet,
    optimizer: torch.optim.Optimizer,
    data: str | os.PathLike | Sequence[str | os.PathLike] | TeamSnapshotDataset | MultiRootDataset,
    cfg: TrainConfig,
    epoch: int,
    device: str | torch.device = "cpu",
    bar=None,
) -> dict[str, float]:
    """One epoch of behaviour cloning, exactly as :func:`train` runs it.

    ``cfg.iterations`` cross-entropy steps (batches of ``cfg.batch_size`` team
    snapshots, every live robot's label) on the *training split* of ``data``, in the
    order seeded by ``(cfg.seed, epoch)`` (module docstring, "Epochs and data order");
    ``cfg``'s other fields are not read (the optimizer is the caller's).

    Args:
        net: the network (put in train mode).
        optimizer: its optimizer (stepped ``cfg.iterations`` times).
        data: a data set folder; a sequence of folders, whose training splits are
            trained on together, uniformly over all their snapshots
            (:class:`~mrpp_agents.data.MultiRootDataset`); or such a dataset object.
        cfg: ``iterations``, ``batch_size``, ``seed``, ``num_workers``.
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
    batches = _epoch_batches(data, cfg, epoch)
    return _fit_epoch(net, optimizer, batches, torch.device(device), bar)


def _fit_epoch(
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


class _MetricsCsv:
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
