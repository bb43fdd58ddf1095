"""The decisive communication comparison (issue 28): does GeoGNN beat the CNN because
of what its neighbours know?

Arms (:data:`ARMS`), every one trained end to end by behaviour cloning with one recipe
(:class:`CommunicationConfig`) on one data set, at every seed of ``seeds`` (a seed sets
the encoder's initialisation and the data order):

=====================  ============================================================
arm                    what it is
=====================  ============================================================
``cnn``                encoder + action mapper, no neighbours (the baseline)
``geognn``             GeoGNN at ``hops`` interaction layers (the model under test)
``geognn-shuffled``    GeoGNN under the shuffled-neighbour control
                       (:mod:`mrpp_agents.data.controls`) in training *and* test
``geognn`` no edges    each ``geognn`` network evaluated with every edge dropped
=====================  ============================================================

Open loop: every network's argmax on every live robot of the test split
(:func:`mrpp_agents.evaluation.offline.network_predictions`), so all arms score the same
robots; differences with the two-level bootstrap over training seeds and test worlds
(:func:`mrpp_agents.bench.paired.open_loop_difference`). Closed loop: each ``cnn`` and
``geognn`` seed's ``best.pt`` inside the safe execution on the same ``eval_maps`` worlds
of the data set's config (evaluation stream ``eval_seed``), paired per world with the
world identity checked (:func:`mrpp_agents.bench.paired.closed_loop_difference`).

The decision rule (:func:`decide`; written in ``results/communication/REPORT.md``
before any run): communication helps on the data set iff GeoGNN − CNN **and** GeoGNN −
GeoGNN-shuffled both have 95 % intervals of open-loop test accuracy above 0, with at
least :data:`MIN_SEEDS` seeds per arm.

Every run is checked against the recipe before it is used (:func:`check_run`: the
training settings, the network and the data set's manifest), so a comparison never
mixes recipes or data. Runs, predictions and episodes are cached in the run folders:
rerunning continues where it stopped (a run with a ``last.pt`` resumes).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mrpp_agents.bc.config import TrainConfig
from mrpp_agents.bench.episodes import episodes_cache_file, run_episodes
from mrpp_agents.bench.paired import (
    PREDICTIONS_FILE,
    PREDICTIONS_NO_EDGES_FILE,
    closed_loop_difference,
    load_predictions,
    open_loop_difference,
    save_predictions,
)
from mrpp_agents.nn import PAPER_ENCODER_CHANNELS
from mrpp_agents.runs.checkpoint import read_json, read_run_config
from mrpp_env._util.validation import check_int
from mrpp_env.action_metrics import Predictions
from mrpp_env.metrics import EpisodeRecord

__all__ = [
    "ARMS",
    "COMPARISONS",
    "MIN_SEEDS",
    "Arm",
    "CommunicationConfig",
    "check_run",
    "closed_loop_episodes",
    "compare",
    "decide",
    "open_loop_predictions",
    "run_dir",
    "train_runs",
]

MIN_SEEDS = 3
"""Training seeds per arm the decision needs (issue 28)."""


@dataclass(frozen=True)
class Arm:
    """One arm: ``model`` at ``hops`` (0 for the CNN), neighbours ``own`` or
    ``shuffled`` (:attr:`mrpp_agents.bc.config.TrainConfig.neighbours`)."""

    model: str
    hops: int
    neighbours: str = "own"

    @property
    def closed_loop(self) -> bool:
        """Whether the arm is a policy (the control is open loop only)."""
        return self.neighbours == "own"


ARMS: dict[str, Arm] = {
    "cnn": Arm("cnn", 0),
    "geognn": Arm("geognn", 2),
    "geognn-shuffled": Arm("geognn", 2, "shuffled"),
}
"""The trained arms, by run-name prefix (``geognn`` no edges is an evaluation of
``geognn``)."""

COMPARISONS: tuple[tuple[str, str, str], ...] = (
    ("geognn - cnn", "cnn", "geognn"),
    ("geognn - geognn-shuffled", "geognn-shuffled", "geognn"),
    ("geognn - geognn(no edges)", "geognn:no-edges", "geognn"),
    ("geognn-shuffled - cnn", "cnn", "geognn-shuffled"),
)
"""``(label, baseline, candidate)`` of the open-loop table; the first two decide."""


@dataclass(frozen=True)
class CommunicationConfig:
    """The recipe shared by every arm, and the comparison's sample.

    Attributes:
        seeds: training seeds of every arm.
        epochs, iterations, batch_size, lr, weight_decay, augment: the
            :class:`~mrpp_agents.bc.config.TrainConfig` of every run (``epochs *
            iterations`` optimizer steps of ``batch_size`` team snapshots; Adam at ``lr``
            with BC's ``ReduceLROnPlateau`` on the validation loss).
        encoder_channels: the encoder's block widths (``(16, 32, 64)``: ~3x cheaper
            per CPU step than the paper's ``(32, 64, 128)``, chosen because the
            learning curves of ``results/curves_walls`` were still rising at the
            budget the paper's encoder allows here).
        hops: GeoGNN's interaction layers.
        eval_maps, eval_seed: closed-loop worlds of the data set's config.
        samples, bootstrap_seed: the two-level bootstrap.
    """

    seeds: tuple[int, ...] = (0, 1, 2)
    epochs: int = 30
    iterations: int = 100
    batch_size: int = 16
    lr: float = 1e-3
    weight_decay: float = 1e-4
    augment: str = "d4"
    encoder_channels: tuple[int, ...] = (16, 32, 64)
    hops: int = 2
    eval_maps: int = 200
    eval_seed: int = 0
    samples: int = 1000
    bootstrap_seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))
        object.__setattr__(self, "encoder_channels", tuple(self.encoder_channels))
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"CommunicationConfig.seeds must be distinct, got {self.seeds}")
        for name in ("epochs", "iterations", "batch_size", "hops", "eval_maps", "samples"):
            check_int("CommunicationConfig", name, getattr(self, name), 1)

    def arm(self, name: str) -> Arm:
        """The arm ``name`` with this recipe's hops (a GNN's)."""
        if name not in ARMS:
            raise ValueError(f"arm must be one of {sorted(ARMS)}, got {name!r}")
        arm = ARMS[name]
        return dataclasses.replace(arm, hops=self.hops) if arm.hops else arm

    def train_config(self, arm: str, seed: int, **runtime: Any) -> TrainConfig:
        """The run's settings; ``runtime`` = fields that do not change the result's
        meaning (``threads``, ``channels_last``, ``device``, ``num_workers``)."""
        return TrainConfig(
            epochs=self.epochs,
            iterations=self.iterations,
            batch_size=self.batch_size,
            lr=self.lr,
            weight_decay=self.weight_decay,
            augment=self.augment,
            neighbours=self.arm(arm).neighbours,
            seed=seed,
            **runtime,
        )

    def model_options(self) -> dict[str, Any]:
        """The :class:`~mrpp_agents.nn.PolicyNet` options of every run."""
        if self.encoder_channels == PAPER_ENCODER_CHANNELS:
            return {}
        return {"encoder_channels": self.encoder_channels}

    def runs(self) -> list[tuple[str, int]]:
        """Every ``(arm, seed)``, seed-major (a partial sweep has whole seeds)."""
        return [(arm, seed) for seed in self.seeds for arm in ARMS]


RUNTIME_FIELDS = ("threads", "channels_last", "device", "num_workers", "compile")
"""Training fields a run may set freely: speed only. ``amp`` is not one (it changes the
numerics), so :func:`check_run` requires the recipe's (off)."""


def run_dir(runs: str | os.PathLike, arm: str, seed: int) -> Path:
    """``runs/{arm}-s{seed}``."""
    return Path(runs) / f"{arm}-s{seed}"


def check_run(path: Path, cfg: CommunicationConfig, arm: str, seed: int, data: Path) -> None:
    """``path`` was trained with this recipe, network and data set.

    Raises:
        ValueError: naming the run, the field, its value and the recipe's.
    """
    stored = read_run_config(path)
    want = dataclasses.asdict(cfg.train_config(arm, seed))
    for field, value in stored["training"].items():
        if field in RUNTIME_FIELDS:
            continue
        if field in want and value != want[field]:
            raise ValueError(f"{path}: training.{field} is {value!r}, the recipe's {want[field]!r}")
    model, spec = stored["model"], cfg.arm(arm)
    channels = list(model.get("encoder_channels", PAPER_ENCODER_CHANNELS))
    for field, value, expected in (
        ("name", model["name"], spec.model),
        ("hops", model["hops"], spec.hops),
        ("encoder_channels", channels, list(cfg.encoder_channels)),
    ):
        if value != expected:
            raise ValueError(f"{path}: model.{field} is {value!r}, the recipe's {expected!r}")
    from mrpp_agents.bc.records import data_record  # lazy: torch

    here = data_record(data)
    if stored["data"].get("manifest_sha256") != here["manifest_sha256"]:
        raise ValueError(
            f"{path}: trained on another data set (manifest_sha256 "
            f"{stored['data'].get('manifest_sha256')!r}), not {data} ({here['dataset']})"
        )


def train_runs(
    cfg: CommunicationConfig,
    data: str | os.PathLike,
    runs: str | os.PathLike,
    shard: tuple[int, int] = (0, 1),
    progress: bool = True,
    **runtime: Any,
) -> list[Path]:
    """Train (or finish) every run of shard ``(k, n)`` (runs ``k, k+n, ...`` of
    :meth:`CommunicationConfig.runs`): a run with ``test_metrics.json`` is done, one
    with ``last.pt`` resumes. Returns the shard's run folders."""
    from mrpp_agents.bc.train import train  # lazy: the training loop

    k, n = shard
    if not 0 <= k < n:
        raise ValueError(f"shard must be (k, n) with 0 <= k < n, got {shard}")
    done = []
    for arm, seed in cfg.runs()[k::n]:
        out = run_dir(runs, arm, seed)
        if not (out / "test_metrics.json").exists():
            resume = (out / "last.pt").exists()
            spec = cfg.arm(arm)
            train(
                spec.model,
                data,
                out,
                hops=spec.hops if spec.hops else None,
                config=cfg.train_config(arm, seed, **runtime),
                model_options=cfg.model_options(),
                resume=resume,
                progress=progress,
            )
        check_run(out, cfg, arm, seed, Path(data))
        done.append(out)
    return done


def _cached(path: Path, compute: Callable[[], Any], save, load) -> Any:
    if path.exists():
        return load(path)
    value = compute()
    save(path, value)
    return value


def open_loop_predictions(path: Path, data: Path, arm: Arm) -> dict[str, Predictions]:
    """``{"": test predictions, "no-edges": ... (a GNN of own neighbours)}`` of a run's
    ``best.pt`` on ``data``'s test split, cached in the run folder; an arm under the
    control is tested under it."""
    from mrpp_agents.evaluation.offline import network_predictions  # lazy: torch
    from mrpp_agents.runs.checkpoint import load_network

    net = None

    def predict(**kwargs: Any) -> Callable[[], Predictions]:
        def run() -> Predictions:
            nonlocal net
            net = net or load_network(path)
            return network_predictions(net, data, "test", **kwargs)

        return run

    out = {
        "": _cached(
            path / PREDICTIONS_FILE,
            predict(neighbours=arm.neighbours),
            save_predictions,
            load_predictions,
        )
    }
    if arm.hops and arm.closed_loop:
        out["no-edges"] = _cached(
            path / PREDICTIONS_NO_EDGES_FILE,
            predict(drop_edges=True),
            save_predictions,
            load_predictions,
        )
    return out


def closed_loop_episodes(
    path: Path, data: Path, cfg: CommunicationConfig, progress: bool = False
) -> list[EpisodeRecord]:
    """A run's ``best.pt`` inside the safe execution on the comparison's
    ``cfg.eval_maps`` worlds (the data set's env config, evaluation stream
    ``cfg.eval_seed``), cached in the run folder under
    :func:`~mrpp_agents.bench.episodes.episodes_cache_file`'s name (shared with the other
    comparisons that test on the same worlds)."""
    from mrpp_env.datasets import DatasetReader

    config = DatasetReader(data).config
    file = episodes_cache_file(config, cfg.eval_maps, cfg.eval_seed)
    return run_episodes(path, file, config, cfg.eval_maps, cfg.eval_seed, progress=progress)


def decide(open_loop: dict[str, dict[str, dict[str, float]]], seeds: dict[str, int]) -> dict:
    """The decision rule (module docstring) on :func:`compare`'s open-loop differences
    (``{label: {metric: {"value", "ci_low", "ci_high"}}}``) and the seeds per arm."""
    deciding = [label for label, *_ in COMPARISONS[:2]]
    few = {a: s for a, s in seeds.items() if s < MIN_SEEDS}
    above = {label: open_loop[label]["accuracy"]["ci_low"] > 0 for label in deciding}
    if few:
        verdict = "undecided"
        reason = f"fewer than {MIN_SEEDS} seeds for {few}: the rule needs {MIN_SEEDS} per arm"
    elif all(above.values()):
        verdict, reason = "helps", "both deciding intervals are above 0"
    else:
        verdict = "not shown"
        reason = "interval includes or is below 0: " + ", ".join(
            label for label, ok in above.items() if not ok
        )
    return {"verdict": verdict, "reason": reason, "above_zero": above}


def compare(
    cfg: CommunicationConfig,
    data: str | os.PathLike,
    runs: str | os.PathLike,
    closed_loop: bool = True,
    progress: bool = False,
) -> dict[str, Any]:
    """The comparison over the finished runs (every arm needs >= 1 finished seed; the
    decision needs :data:`MIN_SEEDS`): per-run test metrics, the open-loop differences
    of :data:`COMPARISONS`, the closed-loop GeoGNN − CNN and the decision."""
    data = Path(data)
    finished = _finished_runs(cfg, data, runs)
    predictions: dict[str, list[Predictions]] = {}
    per_run: list[dict[str, Any]] = []
    for arm, seed, path in finished:
        spec = cfg.arm(arm)
        preds = open_loop_predictions(path, data, spec)
        for suffix, p in preds.items():
            predictions.setdefault(f"{arm}:{suffix}" if suffix else arm, []).append(p)
        per_run.append(_run_summary(arm, seed, path, preds))
    missing = sorted(set(ARMS) - {arm for arm, *_ in finished})
    if missing:
        raise ValueError(f"no finished run of arm(s) {missing} in {runs}")
    open_loop = {
        label: open_loop_difference(
            predictions[base], predictions[cand], cfg.samples, cfg.bootstrap_seed
        )
        for label, base, cand in COMPARISONS
    }
    seeds = {arm: len(predictions[arm]) for arm in ARMS}
    result: dict[str, Any] = {
        "config": dataclasses.asdict(cfg),
        "data": str(data),
        "runs": per_run,
        "seeds": seeds,
        "open_loop": open_loop,
        "decision": decide(open_loop, seeds),
    }
    if closed_loop:
        episodes = {
            arm: [
                closed_loop_episodes(path, data, cfg, progress)
                for a, _, path in finished
                if a == arm
            ]
            for arm in ("cnn", "geognn")
        }
        result["closed_loop"] = {
            "geognn - cnn": closed_loop_difference(
                episodes["cnn"], episodes["geognn"], cfg.samples, cfg.bootstrap_seed
            ),
            "maps": cfg.eval_maps,
            "seeds": {arm: len(e) for arm, e in episodes.items()},
        }
    return result


def _finished_runs(
    cfg: CommunicationConfig, data: Path, runs: str | os.PathLike
) -> list[tuple[str, int, Path]]:
    out = []
    for arm, seed in cfg.runs():
        path = run_dir(runs, arm, seed)
        if (path / "test_metrics.json").exists():
            check_run(path, cfg, arm, seed, data)
            out.append((arm, seed, path))
    return out


def _run_summary(arm: str, seed: int, path: Path, preds: dict[str, Predictions]) -> dict:
    metrics = read_json(path / "test_metrics.json", "test metrics")
    row = {
        "arm": arm,
        "seed": seed,
        "best_val_accuracy": metrics["best_val_accuracy"],
        "test_accuracy": float(preds[""].per_robot()["accuracy"].mean()),
        "test_robots": int(len(preds[""].labels)),
    }
    if "no-edges" in preds:
        row["test_accuracy_no_edges"] = float(preds["no-edges"].per_robot()["accuracy"].mean())
    return row
