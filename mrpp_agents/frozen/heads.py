"""Heads on a frozen encoder: train a network's interaction layers and action mapper on
cached encoder features (:mod:`mrpp_agents.frozen.cache`), the encoder fixed.

This is the frozen-encoder protocol of the ``cpu`` bench preset: one CNN is trained end
to end (stage 1, :func:`mrpp_agents.bc.train.train`); its encoder's features are cached;
then every model's head — the CNN's action mapper alone, and each GNN's interaction
layers + mapper — is trained on the same features (stage 2). Every compared policy then
sees exactly the same per-robot features and differs only in what it does with its
neighbours, and a head costs milliseconds per step instead of a convolutional forward
and backward, so the budget buys many steps and seeds.

Protocol (:class:`HeadConfig`):

* The head starts from the seed's own initialisation (``torch.manual_seed(seed)``, the
  layers' ``init``) — the stage-1 mapper is *not* reused, so the CNN head and the GNN
  heads start alike.
* Adam (lr 1e-3, weight decay 1e-4, the BC defaults), cosine decay of the learning rate
  to 0 over ``steps``, batches of ``batch_size`` team snapshots, cross-entropy on every
  live robot.
* Data order: pass ``p`` over the training split is a permutation seeded by ``(seed,
  p)``; step ``t`` takes batch ``t mod (S // batch_size)`` of pass ``t // (S //
  batch_size)`` (the last incomplete batch of a pass is dropped). The order is a
  function of the step, so a resumed run sees exactly the data it would have seen.
* Validation accuracy every ``eval_every`` steps (and at the end); the best is kept
  (``best.pt``); the test split is read once, for the best checkpoint.
* The run directory is a normal one (:mod:`mrpp_agents.runs.rundir`): ``best.pt`` holds the
  *whole* network (stage-1 encoder + trained head), so every command that takes a run
  directory (``evaluate``, ``finetune``, the harness) uses it as is. ``config.json``
  records ``"training": {"protocol": "frozen-encoder", **HeadConfig}`` and the cache's
  encoder checkpoint hash; a resume refuses another cache, network or setting except
  ``steps`` (a new total) and ``eval_every``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from tqdm.auto import tqdm

from mrpp_agents.bc.config import ModelSpec
from mrpp_agents.bc.records import TEST_FILE, test_record
from mrpp_agents.frozen.cache import CachedSplit, load_cache
from mrpp_agents.nn import PolicyNet
from mrpp_agents.runs.checkpoint import BEST_FILE, LAST_FILE, load_network, load_state, sha256_file
from mrpp_agents.runs.rundir import ResumeError, RunDir, deterministic, resume_settings
from mrpp_env._util.validation import check_float, check_int, from_fields
from mrpp_env.action_metrics import METRICS, Predictions

__all__ = ["HEAD_RESUMABLE", "PROTOCOL", "HeadConfig", "head_predictions", "train_head"]

PROTOCOL = "frozen-encoder"
CURVE_FILE = "curve.json"
"""Per evaluation: step, lr, mean train loss since the last, val loss and accuracy."""
_OWNER = "HeadConfig"


@dataclass(frozen=True)
class HeadConfig:
    """Settings of one head-training run (module docstring)."""

    steps: int = 5000
    batch_size: int = 16
    lr: float = 1e-3
    weight_decay: float = 1e-4
    eval_every: int = 250
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("steps", "batch_size", "eval_every"):
            check_int(_OWNER, name, getattr(self, name), 1)
        check_float(_OWNER, "lr", self.lr)
        check_float(_OWNER, "weight_decay", self.weight_decay, strict=False)
        check_int(_OWNER, "seed", self.seed, 0)

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> HeadConfig:
        """From ``config.json``'s ``"training"`` (the ``protocol`` key removed)."""
        return from_fields(cls, {k: v for k, v in data.items() if k != "protocol"})


HEAD_RESUMABLE: dict[str, str] = {
    "steps": "a new total number of steps (the cosine schedule is stretched to it)",
    "eval_every": "how often validation runs (selection may differ from an uninterrupted run)",
}
"""The :class:`HeadConfig` fields a resume may change."""


def _logits(net: PolicyNet, split: CachedSplit, snapshots: torch.Tensor, drop_edges: bool):
    features, edge_index, edge_attr, labels, worlds = split.batch(snapshots)
    if drop_edges:
        edge_index, edge_attr = edge_index[:, :0], edge_attr[:0]
    return net.decide(net.interact(features, edge_index, edge_attr)), labels, worlds


@torch.no_grad()
def _split_logits(
    net: PolicyNet, split: CachedSplit, drop_edges: bool, batch_size: int = 256
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(logits (N, 9), labels (N,), node_world (N,))`` of the head (eval mode) on every
    live robot of ``split``, in split order."""
    was_training = net.training
    net.eval()
    parts: list[tuple[torch.Tensor, ...]] = []
    try:
        for start in range(0, split.num_snapshots, batch_size):
            index = torch.arange(start, min(start + batch_size, split.num_snapshots))
            parts.append(_logits(net, split, index, drop_edges))
    finally:
        net.train(was_training)
    if not parts:
        empty = torch.zeros(0, dtype=torch.int64)
        return torch.zeros(0, net.n_actions), empty, empty
    return tuple(torch.cat(p) for p in zip(*parts))  # type: ignore[return-value]


def head_predictions(net: PolicyNet, split: CachedSplit, drop_edges: bool = False) -> Predictions:
    """Argmax actions of ``net``'s head (eval mode) on the cached features of every live
    robot of ``split``, in split order (comparable with
    :func:`mrpp_agents.evaluation.offline.network_predictions` of the whole network)."""
    logits, labels, worlds = _split_logits(net, split, drop_edges)
    return Predictions(
        actions=logits.argmax(dim=1).numpy(),
        labels=labels.numpy(),
        costs=split.costs.numpy().astype("float64"),
        worlds=worlds.numpy(),
    )


def _score(net: PolicyNet, split: CachedSplit) -> dict[str, float]:
    """Loss and :data:`~mrpp_env.action_metrics.METRICS` means over the split's robots."""
    logits, labels, worlds = _split_logits(net, split, False)
    if labels.numel() == 0:
        return {"loss": float("nan"), **dict.fromkeys(METRICS, float("nan")), "robots": 0}
    scored = Predictions(
        actions=logits.argmax(dim=1).numpy(),
        labels=labels.numpy(),
        costs=split.costs.numpy().astype("float64"),
        worlds=worlds.numpy(),
    )
    means = {k: float(v.mean()) for k, v in scored.per_robot().items()}
    loss = float(F.cross_entropy(logits, labels))
    return {"loss": loss, **{k: means[k] for k in METRICS}, "robots": split.num_robots}


def _batch_indices(cfg: HeadConfig, snapshots: int, step: int) -> torch.Tensor:
    per_pass = snapshots // cfg.batch_size
    if per_pass == 0:
        raise ValueError(
            f"HeadConfig.batch_size={cfg.batch_size} is larger than the training split "
            f"({snapshots} snapshots)"
        )
    pass_index, position = divmod(step, per_pass)
    generator = torch.Generator().manual_seed(cfg.seed * 1_000_003 + pass_index)
    order = torch.randperm(snapshots, generator=generator)
    return order[position * cfg.batch_size : (position + 1) * cfg.batch_size]


def _head_parameters(net: PolicyNet) -> list[torch.nn.Parameter]:
    return [*net.layers.parameters(), *net.mapper.parameters()]


def train_head(
    model: str,
    cache: str | os.PathLike,
    out: str | os.PathLike,
    hops: int = 2,
    config: HeadConfig | Mapping[str, Any] | None = None,
    model_options: dict[str, Any] | None = None,
    resume: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Train the head of ``model`` (``hops``, ``model_options``) on feature cache
    ``cache`` into run directory ``out``; returns the test metrics of the best
    checkpoint (also ``test_metrics.json``; the same keys as
    :func:`mrpp_agents.bc.train.train`, plus ``"protocol"``).

    Raises:
        CheckpointError: ``out`` holds a run and ``resume`` is false (or has nothing to
            resume), or the cache or its encoder checkpoint is damaged.
        ResumeError: a resume with another cache, network or a setting it cannot honour.
    """
    cache = Path(cache)
    record, splits = load_cache(cache)
    encoder_run = Path(record["encoder"]["run"])
    if sha256_file(encoder_run / BEST_FILE) != record["encoder"]["best_sha256"]:
        raise ValueError(
            f"{cache}: its encoder checkpoint {encoder_run / BEST_FILE} changed since the "
            "features were cached; rebuild the cache"
        )
    run = RunDir(out)
    spec = ModelSpec(model, hops, model_options or {})
    if resume:
        run.check_resumable()
        stored = run.read_config()
        cfg, changed = resume_settings(
            HeadConfig.from_json(stored["training"]), config, HEAD_RESUMABLE, run.config_path
        )
    else:
        run.check_new()
        cfg = HeadConfig(**config) if isinstance(config, Mapping) else config or HeadConfig()
        stored, changed = None, {}
    with deterministic("cpu"):
        return _train_head(spec, cache, record, splits, run, cfg, stored, changed, progress)


def _train_head(spec, cache, record, splits, run, cfg, stored, changed, progress):
    stage1 = load_network(Path(record["encoder"]["run"]), BEST_FILE)
    torch.manual_seed(cfg.seed)
    net = PolicyNet(
        spec.name,
        spec.hops,
        features=stage1.features,
        map_size=stage1.map_size,
        n_actions=stage1.n_actions,
        r_com=stage1.r_com,
        **{
            "encoder_channels": stage1.encoder.channels,
            "in_channels": stage1.in_channels,
            **dict(spec.options),
        },
    )
    net.encoder.load_state_dict(stage1.encoder.state_dict())
    net.encoder.requires_grad_(False)
    net.encoder.eval()
    run_config = {
        "model": net.config(),
        "training": {"protocol": PROTOCOL, **asdict(cfg)},
        "data": record["data"],
        "encoder": record["encoder"],
        "cache": {"root": str(cache.resolve()), "features": record["features"]},
    }
    params = _head_parameters(net)
    optimizer = torch.optim.Adam(params, lr=cfg.lr, weight_decay=cfg.weight_decay)

    def set_lr(step: int) -> None:
        """Cosine decay from ``lr`` at step 0 to 0 at ``steps``."""
        for group in optimizer.param_groups:
            group["lr"] = cfg.lr * 0.5 * (1 + math.cos(math.pi * min(step, cfg.steps) / cfg.steps))

    def state(step: int, best: float) -> dict[str, Any]:
        return {
            "model": net.state_dict(),
            "optimizer": optimizer.state_dict(),
            "step": step,
            "best_val_accuracy": best,
        }

    if stored is None:
        step, best = 0, -1.0
        run.start(run_config, state(0, best))
    else:
        for key in ("model", "encoder"):
            if stored.get(key) != run_config[key]:
                raise ResumeError(
                    f"{run.config_path}: the run was started with another {key} "
                    f"(stored {stored.get(key)!r}, now {run_config[key]!r})"
                )
        last = run.load(LAST_FILE)
        run.restore_views(last)  # a best.pt or curve cut off from its commit
        load_state(net, last["model"], run.file(LAST_FILE))
        optimizer.load_state_dict(last["optimizer"])
        step, best = int(last["step"]), float(last["best_val_accuracy"])
        if cfg.steps < step:
            raise ResumeError(
                f"{run.config_path}: steps={cfg.steps}, but {step} steps are already done"
            )
        run.record_resume({**stored, **run_config}, {"step": step}, changed)

    train, val = splits["train"], splits["val"]
    rows = run.read_json(CURVE_FILE, {"rows": []})["rows"]
    rows = [r for r in rows if r["step"] <= step]
    bar = tqdm(total=cfg.steps, initial=step, desc=f"head {spec.name} h{spec.hops}",
               unit="step", disable=not progress)  # fmt: skip
    net.train()
    net.encoder.eval()
    loss_sum, seen = 0.0, 0
    while step < cfg.steps:
        logits, labels, _ = _logits(net, train, _batch_indices(cfg, train.num_snapshots, step),
                                    False)  # fmt: skip
        loss = F.cross_entropy(logits, labels)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        set_lr(step)
        optimizer.step()
        step += 1
        loss_sum, seen = loss_sum + loss.item(), seen + 1
        bar.update(1)
        if step % cfg.eval_every == 0 or step == cfg.steps:
            scores = _score(net, val)
            net.train()
            net.encoder.eval()
            rows.append({"step": step, "lr": optimizer.param_groups[0]["lr"],
                         "train_loss": loss_sum / seen, "val_loss": scores["loss"],
                         "val_accuracy": scores["accuracy"]})  # fmt: skip
            loss_sum, seen = 0.0, 0
            bar.set_postfix(val_acc=f"{scores['accuracy']:.3f}")
            improved = scores["accuracy"] > best
            best = max(best, scores["accuracy"])
            run.commit(  # last.pt, then best.pt and the curve (mrpp_agents.runs.rundir)
                state(step, best),
                {
                    "best": net.state_dict() if improved else None,
                    "json": {CURVE_FILE: {"rows": rows}},
                },
            )
    bar.close()

    load_state(net, run.load(BEST_FILE), run.file(BEST_FILE))
    test = _score(net, splits["test"])
    parameters = sum(p.numel() for p in _head_parameters(net))
    result = {**test_record(test, best, spec, parameters, cfg.seed), "protocol": PROTOCOL}
    run.write_json(TEST_FILE, result)
    return result
