"""PPO fine-tuning of a behaviour-cloned policy on the env's rewards (stable-baselines3).

``finetune(init, out)`` starts PPO from the weights of a BC run directory (or a shipped
pretrained name), trains on :class:`mrpp_env.MRPPTeamEnv` (``n_envs`` teams in a
``DummyVecEnv``, or one process each with ``vec_env="subproc"``) and evaluates the
actor in closed loop on fixed held-out worlds every ``eval_every`` team steps. The output directory is a run directory that
``mrpp evaluate --policy OUT`` and :func:`mrpp_agents.policies.registry.load_policy` load:

=================  ===================================================================
``config.json``    format ``mrpp-geognn-run-v1``: ``model`` (the BC network's config),
                   ``training`` (``{"finetune": FinetuneConfig.to_json(), "init":
                   ...}``), ``data`` (the init run's), ``resumes`` (every resume and
                   what it changed)
``best.pt``        :class:`PolicyNet` state dict with the best validation result
                   (success rate, then lower flowtime increase); step 0 is the BC
                   policy, so ``best.pt`` is never worse than BC on validation
``last.pt``        the resume state, tensors and plain values only (read with
                   ``weights_only=True``): ``model`` (the actor as a
                   :class:`PolicyNet` state dict), ``policy`` (the whole SB3 policy:
                   actor and critic), ``optimizer`` (Adam), ``num_timesteps``,
                   ``n_updates``, ``episode_num``, the episode statistics SB3 logs
                   the RNG states (torch, numpy, random) and ``views`` (what the
                   files below say at its step: :mod:`mrpp_agents.runs.rundir`); saved at
                   the start and with every validation, the commit point
``checksums.json`` SHA-256 of ``best.pt`` and ``last.pt``, checked before each load
``eval.csv``       one row per validation: timesteps, metrics with 95 % intervals
``progress.json``  timesteps done, best validation row, the finished flag and
                   ``best_sha256`` (the ``best.pt`` it describes; a ``best.pt`` it
                   does not describe is never loaded)
``episodes.csv``   one row per finished training episode (team env, ordinal, return,
                   length, success): :mod:`mrpp_agents.rl.episodes`
``tensorboard/``   SB3's curves (``rollout/ep_rew_mean``, ``train/*``) and ``eval/*``
=================  ===================================================================

The PPO model is never saved as a stable-baselines3 ``.zip`` nor loaded with
``PPO.load`` (which unpickles the objects such an archive holds): a resume rebuilds
the model from the stored :class:`FinetuneConfig` and the run's network config, then
loads the states of ``last.pt``. A run directory of an older version that has only
``ppo_last.zip`` cannot be resumed (the archive is refused, never read); its
``best.pt`` still loads.

Choices (the issue leaves them open):

* **Validation vs test worlds.** Validation uses :func:`~mrpp_agents.evaluation.closed_loop.
  evaluation_layouts` with ``eval_seed`` (default 1); ``mrpp evaluate`` defaults to seed
  0, so the default report is on worlds the checkpoint selection never saw. Training
  worlds come from the team envs' own generators (``seed + k`` for env ``k``), a
  different stream.
* **Validation protocol** = ``mrpp evaluate``'s: 15 robots (or the env overrides),
  inside :class:`~mrpp_agents.policies.safety.SafeSequentialPolicy` when ``safety`` (default).
  Training rollouts run inside the same safe execution (``shield_rollouts``, the
  default with per-robot credit), sampling the categorical restricted to the actions it
  allows so that the executed action keeps an exact likelihood
  (:mod:`mrpp_agents.rl.shield`); ``shield_rollouts=False`` (and ``advantages="team"``)
  run the raw sampled actions. Measured in ``results/finetune_gain/REPORT.md``:
  from ``geognn-pretrained`` shielded rollouts gain on SR where raw ones do not.
* **Per-robot credit** (``advantages="robot"``, the default): :class:`~mrpp_agents.rl.
  robot_ppo.RobotPPO` gives each robot the advantage of its own reward with a per-robot
  critic; ``"team"`` is SB3's PPO on the summed team reward (one advantage for all
  robots' actions).
* **Critic warm-up.** The value head starts untrained; for the first
  ``critic_warmup`` rollouts only the critic learns (the actor's parameters are
  frozen), so early advantages are not noise that drags the BC actor around.
* **Anchor to BC** (``bc_kl``, default :data:`~mrpp_agents.rl.config.BC_KL` = 1 with
  per-robot credit, 0 with ``"team"``). The loss adds ``bc_kl · KL(π_BC ‖ π)`` over the
  live robots of each minibatch, where ``π_BC`` is a frozen copy of the actor with the
  init's ``best.pt`` (read again on a resume, so a resumed run keeps the same anchor).
  It holds the states whose advantages say little near BC while the rest move; with it
  the CNN encoder can train too (``freeze_encoder=False``, the default): without the
  anchor that collapsed validation SR (0.89 → 0.71 after the first actor update).
* **PPO settings** are the best measured in the README (``benchmarks/finetune_gain.py``,
  200 test worlds, 3 seeds per init, 12,288 team steps = the default ``timesteps``):
  learning rate 2e-4, entropy bonus 0.01, clip 0.1, ``target_kl`` 0.02 early stopping,
  per-robot advantages, shielded rollouts, the discount ``gamma`` = 0.9 (a short
  horizon: a robot's advantage is mostly its own next few steps of geodesic progress),
  and the whole network trained under the BC anchor. From ``geognn-pretrained`` that
  gains SR and flowtime (intervals excluding 0 at every seed); from ``cnn-pretrained``
  flowtime, with an SR gain whose interval reaches 0 on the selection worlds. Runs made
  with earlier defaults keep theirs (``config.json`` stores every field).
* **Timesteps are team steps** (one env step of the whole team); SB3 rounds the budget
  up to whole rollouts of ``n_envs · n_steps``.
* **Progress.** The ``finetune`` bar counts training steps only: its rate and ETA
  exclude validation, which shows its own bar (``validate``, moving with every team
  step of every validation world, ``map k/M`` beside it).
* **Resume** (``resume=True``): the stored settings are the run's
  (:mod:`mrpp_agents.runs.rundir`). A resume honours (:data:`RESUMABLE`) a new
  ``timesteps`` total (extends or shortens the budget; recorded) and ``device``, and
  refuses any other change with :class:`~mrpp_agents.runs.rundir.ResumeError` naming the
  setting. ``config.json``'s ``"training"`` always holds the settings the run
  continues with, and ``"resumes"`` lists every resume and what it changed. Each
  validation is one commit of ``last.pt`` and then the other files
  (:mod:`mrpp_agents.runs.rundir`), and a resume first re-applies ``last.pt``'s views: the
  logs are cut back to its step (episodes of a discarded segment are dropped) and a
  ``best.pt`` / ``progress.json`` cut off by a kill are rewritten.
* **Determinism.** The same ``seed`` gives the same run on CPU with the same
  ``threads`` (default 1; SB3 seeds torch, numpy and the envs;
  ``torch.use_deterministic_algorithms`` is on for CPU runs). Another thread count
  changes float rounding and so, over a run, the sampled actions. A resumed
  run continues from the saved model, optimizer and RNG states, with the team envs
  reseeded from ``seed`` and the timestep count (an episode in progress is not
  saved), so it is reproducible but not bit-identical to an uninterrupted run.

Modules: this module builds the envs and the (Robot)PPO model, starts or resumes the run
directory and runs ``model.learn``; the closed-loop validation, ``best.pt``/``eval.csv``/
``progress.json`` bookkeeping and the SB3 callbacks are :mod:`mrpp_agents.rl.validation`'s
(``_Run``, ``EVAL_COLUMNS``), the resume state
:mod:`mrpp_agents.rl.resume_state`'s and the progress bars :mod:`mrpp_agents.rl.progress`'s.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import CallbackList
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

from mrpp_agents.nn import PolicyNet
from mrpp_agents.rl.config import (  # noqa: F401 (re-exported)
    ADVANTAGES,
    EVAL_FILE,
    EVAL_METRICS,
    PROGRESS_FILE,
    RESUMABLE,
    VEC_ENVS,
    FinetuneConfig,
)
from mrpp_agents.rl.episodes import EpisodeLog
from mrpp_agents.rl.policy import TeamGNNPolicy, load_bc_weights
from mrpp_agents.rl.progress import _Ticking, _TrainingBar  # noqa: F401 (re-exported)
from mrpp_agents.rl.resume_state import _restore, _resume_state
from mrpp_agents.rl.robot_ppo import RobotGNNPolicy, RobotPPO
from mrpp_agents.rl.shield import TeamShield
from mrpp_agents.rl.validation import (  # noqa: F401 (EVAL_COLUMNS re-exported)
    EVAL_COLUMNS,
    _CriticWarmup,
    _Progress,
    _Run,
    _Validation,
)
from mrpp_agents.runs.checkpoint import BEST_FILE, LAST_FILE, load_weights, read_run_config
from mrpp_agents.runs.rundir import ResumeError, RunDir, deterministic, resume_settings
from mrpp_agents.runs.runtime import torch_threads
from mrpp_env.team_env import MRPPTeamEnv


def resolve_init(init: str | os.PathLike) -> tuple[Path, dict[str, Any]]:
    """The run directory of ``init`` (a path or a pretrained name) and its config, whose
    ``model`` is resolved (options an older config lacks take the values that version
    used: :data:`mrpp_agents.nn.LEGACY_LAYER_OPTIONS`)."""
    from mrpp_agents.policies.registry import check_closed_loop, resolve_run_dir

    path = resolve_run_dir(init, name="init")
    config = read_run_config(path)
    check_closed_loop(path, config)  # PPO rolls it out with its real neighbours
    config["model"] = PolicyNet.from_config(config["model"]).config()
    return path, config


def _make_venv(config: FinetuneConfig) -> VecMonitor:
    env_config = config.env_config()

    def make() -> MRPPTeamEnv:
        return MRPPTeamEnv(env_config, team_reward=config.team_reward)

    makers = [make] * config.n_envs
    if config.vec_env == "subproc":
        venv = SubprocVecEnv(makers, start_method="forkserver")
    else:
        venv = DummyVecEnv(makers)
    return VecMonitor(venv, info_keywords=("success_rate",))


def _build_model(
    config: FinetuneConfig, net_config: dict[str, Any], venv: VecMonitor, run: RunDir
) -> PPO:
    """A fresh (Robot)PPO of ``config`` over ``venv`` (random critic, the given actor
    architecture; weights come from the BC run or from ``last.pt``)."""
    algorithm, policy_class = (
        (RobotPPO, RobotGNNPolicy) if config.advantages == "robot" else (PPO, TeamGNNPolicy)
    )
    tensorboard = run.tensorboard_dir()
    extra: dict[str, Any] = {}
    policy_kwargs: dict[str, Any] = {
        "net_config": net_config,
        "freeze_encoder": config.freeze_encoder,
        "value_hidden": config.value_hidden,
    }
    if config.advantages == "robot":
        policy_kwargs["temperature"] = config.temperature
        extra["bc_kl"] = config.bc_kl
    if config.shield_rollouts:
        extra["shield"] = TeamShield(config.env_config(), config.n_envs)
    return algorithm(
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
        policy_kwargs=policy_kwargs,
        tensorboard_log=None if tensorboard is None else str(tensorboard),
        seed=config.seed,
        device=config.device,
        **extra,
    )


def _given(
    config: FinetuneConfig | Mapping[str, Any] | None, timesteps: int | None
) -> FinetuneConfig | Mapping[str, Any] | None:
    """``config`` with the ``timesteps`` argument folded in."""
    if timesteps is None:
        return config
    if config is None:
        return {"timesteps": timesteps}
    if isinstance(config, Mapping):
        if config.get("timesteps", timesteps) != timesteps:
            raise ValueError(
                f"timesteps={timesteps} but config says timesteps={config['timesteps']}"
            )
        return {**config, "timesteps": timesteps}
    return replace(config, timesteps=timesteps)


def finetune(
    init: str | os.PathLike,
    out: str | os.PathLike,
    config: FinetuneConfig | Mapping[str, Any] | None = None,
    resume: bool = False,
    progress: bool = True,
    timesteps: int | None = None,
) -> dict[str, Any]:
    """Fine-tune the BC policy of ``init`` with PPO into the run directory ``out``.

    Args:
        init: a BC run directory (:func:`mrpp_agents.bc.train.train`) or a pretrained name.
        out: output run directory (module table). Must not hold a run unless ``resume``.
        config: the settings. New run: a :class:`FinetuneConfig`, a mapping of its
            fields, or ``None`` (defaults). Resume: ``None`` keeps the stored settings,
            a mapping changes only the fields it names, a :class:`FinetuneConfig` is
            compared field by field; only :data:`RESUMABLE` fields may change.
        resume: continue the run in ``out`` from its ``last.pt``.
        progress: show the training and validation bars and one line per validation.
        timesteps: the total budget in team steps (on resume: a new total, which
            extends or shortens the stored one, and is recorded); overrides
            ``config.timesteps``.

    Returns:
        ``{"out", "timesteps", "baseline", "best", "final", "evaluations"}``: the
        validation rows (dicts of :data:`EVAL_METRICS` with intervals) of the BC policy
        (step 0), of the best checkpoint and of the last one.

    Raises:
        CheckpointError: ``out`` holds a run and ``resume`` is false, has nothing to
            resume, or a file fails its checksum / the tensors-only loader;
            ResumeError (a subclass) for a change a resume cannot honour.
    """
    run = RunDir(out)
    init_dir, init_config = resolve_init(init)
    given = _given(config, timesteps)
    if resume:
        run.check_resumable()
        stored = run.read_config()
        settings, changed = resume_settings(
            FinetuneConfig.from_json(stored["training"]["finetune"]),
            given,
            RESUMABLE,
            run.config_path,
        )
        if init_config["model"] != PolicyNet.from_config(stored["model"]).config():
            raise ResumeError(
                f"{run.config_path}: init {str(init)!r} is another network than the run's "
                f"({init_config['model'].get('name')!r} vs {stored['model'].get('name')!r})"
            )
        resumed: _Resume | None = _Resume(stored, changed)
    else:
        run.check_new()
        settings = FinetuneConfig(**given) if isinstance(given, Mapping) else given
        settings = settings or FinetuneConfig()
        resumed = None
    with deterministic(settings.device), torch_threads(settings.threads or None):
        return _learn(str(init), init_dir, init_config, run, settings, resumed, progress)


@dataclass(frozen=True)
class _Resume:
    """The stored run config and the settings a resume changed."""

    stored: dict[str, Any]
    changed: dict[str, list[Any]]


def _learn(
    init: str,
    init_dir: Path,
    init_config: dict[str, Any],
    run: RunDir,
    config: FinetuneConfig,
    resumed: _Resume | None,
    progress: bool,
) -> dict[str, Any]:
    # ---------------------------------------------------------------- 1. envs, model
    venv = _make_venv(config)
    model = _build_model(config, init_config["model"], venv, run)
    needs_bc = resumed is None or config.bc_kl > 0
    bc_weights = load_weights(init_dir, BEST_FILE) if needs_bc else None
    if config.bc_kl > 0:
        model.anchor_to(bc_weights)  # the init's BC policy, on a resume too
    if resumed is None:
        load_bc_weights(model.policy, bc_weights)
        # Only now, with a model that builds, does ``run`` become a (resumable) run.
        run.start(
            {
                "model": init_config["model"],
                "training": {"finetune": config.to_json(), "init": init},
                "data": init_config.get("data", {}),
            },
            _resume_state(model),
        )
        views: dict[str, Any] | None = {}
    else:
        last = run.load(LAST_FILE, config.device)
        _restore(model, last, run.file(LAST_FILE), venv, config.seed)
        views = run.restore_views(last)  # logs cut back to last.pt, its commit completed
        stored = resumed.stored
        run.record_resume(
            {**stored, "training": {**stored["training"], "finetune": config.to_json()}},
            {"timesteps": int(model.num_timesteps)},
            resumed.changed,
        )

    # ---------------------------------------------------------------- 2. callbacks
    episodes = EpisodeLog(
        resumed=0 if resumed is None else len(resumed.stored.get("resumes", [])) + 1
    )
    state = _Run(run, config, progress, views, int(model.num_timesteps), episodes)
    rollout = config.n_envs * config.n_steps
    remaining = max(0, config.timesteps - model.num_timesteps)
    callbacks = CallbackList(
        [
            _Progress(state, config.timesteps),
            _CriticWarmup(config.critic_warmup, rollout),
            _Validation(state),
            episodes,
        ]
    )

    # ---------------------------------------------------------------- 3. PPO
    if remaining:
        model.learn(
            remaining,
            callback=callbacks,
            reset_num_timesteps=resumed is None,
            tb_log_name="ppo",
            progress_bar=False,
        )

    # ---------------------------------------------------------------- 4. last validation
    last = state.rows[-1]["timesteps"] if state.rows else -1
    final = state.validate(model) if last < model.num_timesteps else None
    if remaining:
        model.logger.dump(model.num_timesteps)
    state.write_progress(model, finished=True)
    rows = state.rows
    venv.close()
    return {
        "out": str(run.path),
        "timesteps": int(model.num_timesteps),
        "baseline": rows[0] if rows else None,
        "best": state.best,
        "final": final or (rows[-1] if rows else None),
        "evaluations": rows,
    }


__all__ = [
    "EVAL_METRICS",
    "RESUMABLE",
    "FinetuneConfig",
    "finetune",
    "resolve_init",
]
