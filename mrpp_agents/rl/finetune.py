"""PPO fine-tuning of a behaviour-cloned policy on the env's rewards (stable-baselines3).

``finetune(init, out)`` starts PPO from the weights of a BC run directory (or a shipped
pretrained name), trains on :class:`mrpp_env.MRPPTeamEnv` (``n_envs`` teams in a
``DummyVecEnv``) and evaluates the actor in closed loop on fixed held-out worlds every
``eval_every`` team steps. The output directory is a run directory that
``mrpp evaluate --policy OUT`` and :func:`mrpp_agents.registry.load_policy` load:

=================  ===================================================================
``config.json``    format ``mrpp-geognn-run-v1``: ``model`` (the BC network's config),
                   ``training`` (``{"finetune": FinetuneConfig, "init": ...}``),
                   ``data`` (the init run's)
``best.pt``        :class:`PolicyNet` state dict with the best validation result
                   (success rate, then lower flowtime increase); step 0 is the BC
                   policy, so ``best.pt`` is never worse than BC on validation
``ppo_last.zip``   the whole SB3 model (actor, critic, Adam state) for ``resume=True``
``eval.csv``       one row per validation: timesteps, metrics with 95 % intervals
``progress.json``  timesteps done, best validation row, the finished flag
``tensorboard/``   SB3's curves (``rollout/ep_rew_mean``, ``train/*``) and ``eval/*``
=================  ===================================================================

Choices (the issue leaves them open):

* **Validation vs test worlds.** Validation uses :func:`~mrpp_agents.evaluate.
  evaluation_layouts` with ``eval_seed`` (default 1); ``mrpp evaluate`` defaults to seed
  0, so the default report is on worlds the checkpoint selection never saw. Training
  worlds come from the team envs' own generators (``seed + k`` for env ``k``), a
  different stream.
* **Validation protocol** = ``mrpp evaluate``'s: 15 robots (or the env overrides),
  inside :class:`~mrpp_agents.safety.SafeSequentialPolicy` when ``safety`` (default).
  Training rollouts run the raw sampled actions (the safety layer would change the
  executed action and so break PPO's likelihood ratio).
* **Per-robot credit** (``advantages="robot"``, the default): :class:`~mrpp_agents.rl.
  robot_ppo.RobotPPO` gives each robot the advantage of its own reward with a per-robot
  critic; ``"team"`` is SB3's PPO on the summed team reward (one advantage for all
  robots' actions).
* **Critic warm-up.** The value head starts untrained; for the first
  ``critic_warmup`` rollouts only the critic learns (the actor's parameters are
  frozen), so early advantages are not noise that drags the BC actor around.
* **PPO settings** are the best of the four recipes measured in the README
  (``benchmarks/finetune_gain.py``): learning rate 2e-4, entropy bonus 0.01, clip 0.1,
  ``target_kl`` 0.02 early stopping, per-robot advantages. Even that recipe's gain over
  BC was small and only borderline significant at 12k team steps.
* **Timesteps are team steps** (one env step of the whole team); SB3 rounds the budget
  up to whole rollouts of ``n_envs · n_steps``.
* **Determinism.** The same ``seed`` gives the same run on CPU (SB3 seeds torch, numpy
  and the envs; ``torch.use_deterministic_algorithms`` is on for CPU runs). A resumed
  run continues from the last saved model and optimizer, with the team envs reseeded
  from ``seed`` and the timestep count, so it is reproducible but not bit-identical
  to an uninterrupted run.
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor
from tqdm.auto import tqdm

import mrpp_env
from mrpp_agents.checkpoint import (
    BEST_FILE,
    CHECKPOINT_FORMAT,
    CONFIG_FILE,
    load_safely,
    read_run_config,
    save_atomic,
    write_json_atomic,
)
from mrpp_agents.evaluate import evaluation_layouts, run_on_layouts
from mrpp_agents.policy import TorchPolicy
from mrpp_agents.pretrained import PRETRAINED, pretrained_path
from mrpp_agents.rl.policy import TeamGNNPolicy, export_policy_net, load_bc_weights
from mrpp_agents.rl.robot_ppo import RobotGNNPolicy, RobotPPO
from mrpp_agents.safety import SafeSequentialPolicy
from mrpp_env.metrics import summarize
from mrpp_env.team_env import TEAM_REWARDS, MRPPTeamEnv
from mrpp_env.validation import check_choice, check_float, check_int, check_int_tuple

ADVANTAGES: tuple[str, ...] = ("robot", "team")
"""``"robot"``: :class:`~mrpp_agents.rl.robot_ppo.RobotPPO` (each robot's own reward,
per-robot critic and GAE); ``"team"``: SB3's PPO on the team reward."""

PPO_FILE = "ppo_last.zip"
EVAL_FILE = "eval.csv"
PROGRESS_FILE = "progress.json"
EVAL_METRICS: tuple[str, ...] = (
    "success_rate",
    "flowtime_increase_success",
    "all_success_rate",
    "collisions_per_robot",
    "makespan",
)
"""Validation metrics written to ``eval.csv`` and TensorBoard (``eval/<name>``)."""


_OWNER = "FinetuneConfig"


@dataclass(frozen=True)
class FinetuneConfig:
    """Every setting of a fine-tuning run (stored in ``config.json``).

    PPO: ``n_envs`` teams × ``n_steps`` steps per rollout, ``n_epochs`` passes of
    minibatches of ``batch_size`` team steps, ``learning_rate``, ``gamma``,
    ``gae_lambda``, ``clip_range``, ``ent_coef``, ``vf_coef``, ``max_grad_norm``,
    ``target_kl`` (``None``: no early stop), ``advantages`` (:data:`ADVANTAGES`).
    Policy: ``freeze_encoder``, ``value_hidden``, ``critic_warmup`` (rollouts). Env: ``map_type``, ``team_reward``,
    ``env_overrides`` (:class:`mrpp_env.EnvConfig` fields). Validation: every
    ``eval_every`` team steps on ``eval_maps`` worlds of ``eval_seed``, with ``safety``.
    """

    timesteps: int = 20_000
    n_envs: int = 4
    n_steps: int = 128
    batch_size: int = 64
    n_epochs: int = 4
    learning_rate: float = 2e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.1
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_kl: float | None = 0.02
    freeze_encoder: bool = True
    value_hidden: tuple[int, ...] = (256, 256)
    critic_warmup: int = 2
    advantages: str = "robot"
    map_type: str = "complex"
    team_reward: str = "sum"
    env_overrides: dict[str, Any] = field(default_factory=dict)
    eval_every: int = 2048
    eval_maps: int = 20
    eval_seed: int = 1
    safety: bool = True
    seed: int = 0
    device: str = "cpu"

    def __post_init__(self) -> None:
        positive = ("timesteps", "n_envs", "n_steps", "batch_size", "n_epochs")
        for name in (*positive, "eval_every", "eval_maps"):
            check_int(_OWNER, name, getattr(self, name), 1)
        for name in ("critic_warmup", "seed", "eval_seed"):
            check_int(_OWNER, name, getattr(self, name), 0)
        for name in ("learning_rate", "clip_range", "max_grad_norm"):
            check_float(_OWNER, name, getattr(self, name))
        for name in ("ent_coef", "vf_coef"):
            check_float(_OWNER, name, getattr(self, name), strict=False)
        for name in ("gamma", "gae_lambda"):
            check_float(_OWNER, name, getattr(self, name), high=1.0)
        if self.target_kl is not None:
            check_float(_OWNER, "target_kl", self.target_kl)
        if self.batch_size < 2 or self.n_envs * self.n_steps < 2:
            raise ValueError(
                "FinetuneConfig.batch_size and n_envs * n_steps must be >= 2 (PPO normalises "
                f"advantages over a minibatch), got batch_size={self.batch_size}, "
                f"n_envs * n_steps={self.n_envs * self.n_steps}"
            )
        object.__setattr__(
            self, "value_hidden", check_int_tuple(_OWNER, "value_hidden", self.value_hidden)
        )
        check_choice(_OWNER, "advantages", self.advantages, ADVANTAGES)
        check_choice(_OWNER, "team_reward", self.team_reward, TEAM_REWARDS)
        if self.device.startswith("cuda") and not torch.cuda.is_available():
            raise ValueError(f"FinetuneConfig.device={self.device!r} but CUDA is not available")
        if not isinstance(self.env_overrides, dict):
            raise ValueError(
                f"FinetuneConfig.env_overrides must be a dict of EnvConfig fields, "
                f"got {self.env_overrides!r}"
            )
        # JSON (config.json) turns tuples into lists; EnvConfig's tuple fields want tuples
        overrides = {
            k: tuple(v) if isinstance(v, list) else v for k, v in self.env_overrides.items()
        }
        object.__setattr__(self, "env_overrides", overrides)
        self.env_config()  # validates map_type and env_overrides (EnvConfig's errors)

    def env_config(self) -> mrpp_env.EnvConfig:
        """The training env's config (no expert labels: RL does not need them)."""
        return mrpp_env.EnvConfig().replace(
            **{**self.env_overrides, "map_type": self.map_type, "expert_labels": False}
        )

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> FinetuneConfig:
        return cls(**data)


# --------------------------------------------------------------------------- callbacks
class _Progress(BaseCallback):
    """A tqdm bar over team steps."""

    def __init__(self, total: int, enabled: bool) -> None:
        super().__init__()
        self.total, self.enabled, self.bar = total, enabled, None

    def _on_training_start(self) -> None:
        self.bar = tqdm(
            total=self.total,
            initial=min(self.num_timesteps, self.total),
            desc="finetune",
            unit="step",
            disable=not self.enabled,
        )

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        self.bar.close()


class _CriticWarmup(BaseCallback):
    """Freeze the actor's parameters for the first ``rollouts`` updates."""

    def __init__(self, rollouts: int, rollout_size: int) -> None:
        super().__init__()
        self.rollouts, self.rollout_size = rollouts, rollout_size

    def _actor_parameters(self) -> list[torch.nn.Parameter]:
        policy: TeamGNNPolicy = self.model.policy
        extractor = policy.features_extractor
        modules = [extractor.layers, policy.mlp_extractor.mapper]
        if not extractor.freeze_encoder:
            modules.append(extractor.encoder)
        return [p for m in modules for p in m.parameters()]

    def _on_rollout_end(self) -> None:
        finished_updates = (self.num_timesteps - 1) // self.rollout_size  # this rollout's index
        warm = finished_updates < self.rollouts
        for p in self._actor_parameters():
            p.requires_grad_(not warm)
        self.logger.record("train/critic_warmup", float(warm))

    def _on_step(self) -> bool:
        return True


class _Validation(BaseCallback):
    """Closed-loop validation of the actor at the start of each due rollout."""

    def __init__(self, run: _Run) -> None:
        super().__init__()
        self.run = run

    def _on_rollout_start(self) -> None:
        if self.num_timesteps >= self.run.next_eval:
            self.run.validate(self.model)

    def _on_step(self) -> bool:
        return True


# --------------------------------------------------------------------------- the run
class _Run:
    """Bookkeeping of one fine-tuning run directory."""

    def __init__(self, out: Path, config: FinetuneConfig, progress: bool) -> None:
        self.out, self.config, self.progress = out, config, progress
        self.eval_config = config.env_config()
        self.layouts = evaluation_layouts(self.eval_config, config.eval_maps, config.eval_seed)
        state = _read_progress(out)
        self.best: dict[str, Any] | None = state.get("best")
        self.rows: list[dict[str, Any]] = state.get("evaluations", [])
        self.next_eval: int = state.get("next_eval", 0)

    def validate(self, model: PPO) -> dict[str, Any]:
        cfg = self.config
        net = export_policy_net(model.policy)
        policy = TorchPolicy(net)
        if cfg.safety:
            policy = SafeSequentialPolicy(policy, self.eval_config)
        t0 = time.perf_counter()
        records = run_on_layouts(policy, self.eval_config, self.layouts)
        summary = summarize(records, seed=cfg.eval_seed)
        row: dict[str, Any] = {"timesteps": int(model.num_timesteps)}
        logger = getattr(model, "_logger", None)
        for name in EVAL_METRICS:
            m = summary[name]
            row.update(
                {name: m["value"], f"{name}_ci_low": m["ci_low"], f"{name}_ci_high": m["ci_high"]}
            )
            if logger is not None:  # a loaded model has none until it learns
                logger.record(f"eval/{name}", m["value"])
        row["seconds"] = round(time.perf_counter() - t0, 2)
        row["best"] = self.best is None or _score(row) > _score(self.best)
        if row["best"]:
            self.best = row
            save_atomic(net.state_dict(), self.out / BEST_FILE)
        self.rows.append(row)
        _append_csv(self.out / EVAL_FILE, row)
        self.next_eval = int(model.num_timesteps) + cfg.eval_every
        model.save(self.out / PPO_FILE)
        self.write_progress(model, finished=False)
        if self.progress:
            tqdm.write(
                f"validation @ {row['timesteps']} steps: SR {row['success_rate']:.3f}, "
                f"FT {100 * row['flowtime_increase_success']:.1f} %"
                + (" (best)" if row["best"] else "")
            )
        return row

    def write_progress(self, model: PPO, finished: bool) -> None:
        write_json_atomic(
            {
                "timesteps": int(model.num_timesteps),
                "next_eval": self.next_eval,
                "best": self.best,
                "evaluations": self.rows,
                "finished": finished,
            },
            self.out / PROGRESS_FILE,
        )


def _score(row: dict[str, Any]) -> tuple[float, float]:
    ft = row["flowtime_increase_success"]
    return (row["success_rate"], -ft if math.isfinite(ft) else -math.inf)


def _read_progress(out: Path) -> dict[str, Any]:
    path = out / PROGRESS_FILE
    return json.loads(path.read_text()) if path.is_file() else {}


def _append_csv(path: Path, row: dict[str, Any]) -> None:
    new = not path.is_file()
    with path.open("a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(row))
        if new:
            writer.writeheader()
        writer.writerow(row)


def resolve_init(init: str | os.PathLike) -> tuple[Path, dict[str, Any]]:
    """The run directory of ``init`` (a path or a pretrained name) and its config."""
    path = pretrained_path(str(init)) if str(init) in PRETRAINED else Path(init)
    if not path.is_dir():
        raise ValueError(
            f"init must be a run directory or one of {sorted(PRETRAINED)}, got {str(init)!r}"
        )
    return path, read_run_config(path)


def _make_venv(config: FinetuneConfig) -> VecMonitor:
    env_config = config.env_config()

    def make() -> MRPPTeamEnv:
        return MRPPTeamEnv(env_config, team_reward=config.team_reward)

    return VecMonitor(DummyVecEnv([make] * config.n_envs), info_keywords=("success_rate",))


def _tensorboard_dir(out: Path) -> str | None:
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        return None
    return str(out / "tensorboard")


def finetune(
    init: str | os.PathLike,
    out: str | os.PathLike,
    config: FinetuneConfig | None = None,
    resume: bool = False,
    progress: bool = True,
    timesteps: int | None = None,
) -> dict[str, Any]:
    """Fine-tune the BC policy of ``init`` with PPO into the run directory ``out``.

    Args:
        init: a BC run directory (:func:`mrpp_agents.train.train`) or a pretrained name.
        out: output run directory (module table). Must not hold a run unless ``resume``.
        config: the settings (default :class:`FinetuneConfig`); on resume the stored
            ones are used and ``config`` must be ``None`` or equal to them.
        resume: continue the run in ``out`` from its ``ppo_last.zip``.
        progress: show a tqdm bar and one line per validation.
        timesteps: on resume, a new total budget (team steps; extends or shortens the
            stored ``config.timesteps``, and is stored); ignored otherwise.

    Returns:
        ``{"out", "timesteps", "baseline", "best", "final", "evaluations"}``: the
        validation rows (dicts of :data:`EVAL_METRICS` with intervals) of the BC policy
        (step 0), of the best checkpoint and of the last one.
    """
    out = Path(out)
    init_dir, init_config = resolve_init(init)
    config_path = out / CONFIG_FILE
    if resume:
        if not (out / PPO_FILE).is_file():
            raise ValueError(f"{out}: nothing to resume (no {PPO_FILE})")
        run_config = read_run_config(out)
        stored = FinetuneConfig.from_json(run_config["training"]["finetune"])
        if config is not None and config != stored:
            raise ValueError(f"{out}: resume with a different config than the stored one")
        config = stored
        if timesteps is not None and timesteps != config.timesteps:
            config = replace(config, timesteps=timesteps)
            run_config["training"]["finetune"] = asdict(config)
            write_json_atomic(run_config, config_path)
    else:
        if config_path.exists():
            raise ValueError(
                f"{out}: already holds a run; resume it (--resume, resume=True) or pick a new directory"
            )
        config = config or FinetuneConfig()
    device = torch.device(config.device)
    previous = torch.are_deterministic_algorithms_enabled()
    torch.use_deterministic_algorithms(device.type == "cpu" or previous)
    try:
        return _learn(str(init), init_dir, init_config, out, config, resume, progress)
    finally:
        torch.use_deterministic_algorithms(previous)


def _learn(init, init_dir, init_config, out: Path, config: FinetuneConfig, resume, progress):
    venv = _make_venv(config)
    tensorboard = _tensorboard_dir(out)
    algorithm, policy_class = (
        (RobotPPO, RobotGNNPolicy) if config.advantages == "robot" else (PPO, TeamGNNPolicy)
    )
    if resume:
        model = algorithm.load(out / PPO_FILE, env=venv, device=config.device)
        model.tensorboard_log = tensorboard
        venv.seed(config.seed + model.num_timesteps)
        model._last_obs = None  # force a reset with the new seeds
    else:
        model = algorithm(
            policy_class,
            venv,
            learning_rate=config.learning_rate,
            n_steps=config.n_steps,
            batch_size=config.batch_size,
            n_epochs=config.n_epochs,
            gamma=config.gamma,
            gae_lambda=config.gae_lambda,
            clip_range=config.clip_range,
            ent_coef=config.ent_coef,
            vf_coef=config.vf_coef,
            max_grad_norm=config.max_grad_norm,
            target_kl=config.target_kl,
            policy_kwargs={
                "net_config": init_config["model"],
                "freeze_encoder": config.freeze_encoder,
                "value_hidden": config.value_hidden,
            },
            tensorboard_log=tensorboard,
            seed=config.seed,
            device=config.device,
        )
        load_bc_weights(model.policy, load_safely(init_dir / BEST_FILE, "cpu"))
        # Only now, with a model that builds, does ``out`` become a (resumable) run.
        out.mkdir(parents=True, exist_ok=True)
        write_json_atomic(
            {
                "format": CHECKPOINT_FORMAT,
                "model": init_config["model"],
                "training": {"finetune": asdict(config), "init": init},
                "data": init_config.get("data", {}),
            },
            out / CONFIG_FILE,
        )
        model.save(out / PPO_FILE)
    run = _Run(out, config, progress)
    rollout = config.n_envs * config.n_steps
    remaining = max(0, config.timesteps - model.num_timesteps)
    callbacks = CallbackList(
        [
            _Progress(config.timesteps, progress),
            _CriticWarmup(config.critic_warmup, rollout),
            _Validation(run),
        ]
    )
    if remaining:
        model.learn(
            remaining,
            callback=callbacks,
            reset_num_timesteps=not resume,
            tb_log_name="ppo",
            progress_bar=False,
        )
    last = run.rows[-1]["timesteps"] if run.rows else -1
    final = run.validate(model) if last < model.num_timesteps else None
    if remaining:
        model.logger.dump(model.num_timesteps)
    run.write_progress(model, finished=True)
    rows = run.rows
    venv.close()
    return {
        "out": str(out),
        "timesteps": int(model.num_timesteps),
        "baseline": rows[0] if rows else None,
        "best": run.best,
        "final": final or (rows[-1] if rows else None),
        "evaluations": rows,
    }


__all__ = ["EVAL_METRICS", "FinetuneConfig", "finetune", "resolve_init"]
