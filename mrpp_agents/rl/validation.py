"""The validation and bookkeeping of one fine-tuning run directory
(:mod:`mrpp_agents.rl.finetune`): :class:`_Run` validates the actor in closed loop on the
run's fixed worlds, keeps ``best.pt`` (success rate, then lower flowtime increase),
``last.pt``, ``eval.csv`` (:data:`EVAL_COLUMNS`), ``episodes.csv`` and ``progress.json``,
each validation one commit (:meth:`mrpp_agents.runs.rundir.RunDir.commit`: ``last.pt`` first,
then the logs, ``best.pt`` and ``progress.json``; a resume cuts the logs back); the
stable-baselines3 callbacks that drive it during ``model.learn`` (:class:`_Progress`, the
training bar; :class:`_CriticWarmup`, the actor frozen for the first rollouts;
:class:`_Validation`, a validation at the start of each due rollout). The names keep the
leading underscore of the rest of :mod:`mrpp_agents.rl` (internal to fine-tuning) and are
re-exported from :mod:`mrpp_agents.rl.finetune`, where tests patch
``_Run.validate``.
"""

from __future__ import annotations

import time
from typing import Any

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from tqdm.auto import tqdm

from mrpp_agents.evaluation.worlds import evaluation_layouts, run_on_layouts, validation_score
from mrpp_agents.policies.protocol import TorchPolicy
from mrpp_agents.policies.safety import SafeSequentialPolicy
from mrpp_agents.rl.config import EVAL_FILE, EVAL_METRICS, PROGRESS_FILE, FinetuneConfig
from mrpp_agents.rl.episodes import EPISODE_COLUMNS, EPISODES_FILE, EpisodeLog
from mrpp_agents.rl.policy import TeamGNNPolicy, export_policy_net
from mrpp_agents.rl.progress import _Ticking, _TrainingBar
from mrpp_agents.rl.resume_state import _resume_state
from mrpp_agents.runs.rundir import RunDir, log_update, write_log
from mrpp_env.metrics import summarize

__all__ = ["EVAL_COLUMNS"]


# --------------------------------------------------------------------------- callbacks
class _Progress(BaseCallback):
    """The training bar (:class:`_TrainingBar`), shared with the run's validations."""

    def __init__(self, run: _Run, total: int) -> None:
        super().__init__()
        self.run, self.total = run, total

    def _on_training_start(self) -> None:
        self.run.training_bar = _TrainingBar(self.total, self.num_timesteps, self.run.progress)

    def _on_step(self) -> bool:
        self.run.training_bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        self.run.training_bar.close()
        self.run.training_bar = None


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
    """Validation and bookkeeping of one fine-tuning run directory.

    Args:
        run: the run directory.
        config: the run's settings.
        progress: show the bars.
        views: the views of ``last.pt`` (:meth:`RunDir.restore_views`; ``{}`` for a
            new run), or ``None`` for a ``last.pt`` of an older version, whose
            ``progress.json`` is read and whose logs are cut back to ``point``.
        point: ``last.pt``'s timesteps.
        episodes: the callback whose rows each validation commits.
    """

    def __init__(
        self,
        run: RunDir,
        config: FinetuneConfig,
        progress: bool,
        views: dict[str, Any] | None,
        point: int,
        episodes: EpisodeLog,
    ) -> None:
        self.run, self.config, self.progress, self.episodes = run, config, progress, episodes
        self.eval_config = config.env_config()
        self.layouts = evaluation_layouts(self.eval_config, config.eval_maps, config.eval_seed)
        if views is None:  # an older version's run: its progress.json, logs cut to `point`
            state = run.read_json(PROGRESS_FILE, default={})
            self.committed: int | None = point
            write_log(run.file(EVAL_FILE), self._eval_log(state.get("evaluations", []), None))
            write_log(run.file(EPISODES_FILE), self._episode_log([]))
        else:
            state = views.get("json", {}).get(PROGRESS_FILE, {})
            self.committed = state.get("timesteps")
        self.best: dict[str, Any] | None = state.get("best")
        self.rows: list[dict[str, Any]] = list(state.get("evaluations", []))
        self.next_eval: int = state.get("next_eval", 0)
        self.training_bar: _TrainingBar | None = None

    def _eval_log(self, rows: list[dict[str, Any]], after: int | None) -> dict[str, Any]:
        return log_update(EVAL_COLUMNS, "timesteps", rows, after)

    def _episode_log(self, rows: list[dict[str, Any]]) -> dict[str, Any]:
        return log_update(EPISODE_COLUMNS, "timesteps", rows, self.committed)

    def validate(self, model: PPO) -> dict[str, Any]:
        if self.training_bar is None:
            return self._validate(model)
        with self.training_bar.paused():
            return self._validate(model)

    def _validate(self, model: PPO) -> dict[str, Any]:
        cfg = self.config
        net = export_policy_net(model.policy)
        policy = TorchPolicy(net)
        if cfg.safety:
            policy = SafeSequentialPolicy(policy, self.eval_config)
        t0 = time.perf_counter()
        steps = self.eval_config.max_cycles
        bar = tqdm(
            total=len(self.layouts) * steps,
            desc=f"validate @ {int(model.num_timesteps)}",
            unit="step",
            leave=False,
            disable=not self.progress,
        )
        ticking = _Ticking(policy, bar, steps, len(self.layouts))
        records = run_on_layouts(ticking, self.eval_config, self.layouts)
        ticking.close()
        bar.close()
        summary = summarize(records, seed=cfg.eval_seed)
        row: dict[str, Any] = {"timesteps": int(model.num_timesteps)}
        logger = getattr(model, "_logger", None)
        for name in EVAL_METRICS:
            m = summary[name]
            row.update(
                {name: m["value"], f"{name}_ci_low": m["ci_low"], f"{name}_ci_high": m["ci_high"]}
            )
            if logger is not None:  # a model has none until it learns
                logger.record(f"eval/{name}", m["value"])
        row["seconds"] = round(time.perf_counter() - t0, 2)
        row["best"] = self.best is None or _score(row) > _score(self.best)
        if row["best"]:
            self.best = row
        self.rows.append(row)
        self.next_eval = int(model.num_timesteps) + cfg.eval_every
        views = {
            "best": net.state_dict() if row["best"] else None,
            "logs": {
                EVAL_FILE: self._eval_log([row], self.committed),
                EPISODES_FILE: self._episode_log(self.episodes.take()),
            },
            "json": {PROGRESS_FILE: self._progress(model, finished=False)},
        }
        self.run.commit(_resume_state(model), views)
        self.committed = int(model.num_timesteps)
        if self.progress:
            tqdm.write(
                f"validation @ {row['timesteps']} steps: SR {row['success_rate']:.3f}, "
                f"FT {100 * row['flowtime_increase_success']:.1f} %"
                + (" (best)" if row["best"] else "")
                + f" [{row['seconds']:.0f} s]"
            )
        return row

    def _progress(self, model: PPO, finished: bool) -> dict[str, Any]:
        """``progress.json`` (``best_sha256`` is added when it is written)."""
        return {
            "timesteps": int(model.num_timesteps),
            "next_eval": self.next_eval,
            "best": self.best,
            "evaluations": self.rows,
            "finished": finished,
        }

    def write_progress(self, model: PPO, finished: bool) -> None:
        self.run.write_views({"json": {PROGRESS_FILE: self._progress(model, finished)}})


def _score(row: dict[str, Any]) -> tuple[float, float]:
    return validation_score(row["success_rate"], row["flowtime_increase_success"])


EVAL_COLUMNS: tuple[str, ...] = (
    "timesteps",
    *(f"{name}{end}" for name in EVAL_METRICS for end in ("", "_ci_low", "_ci_high")),
    "seconds",
    "best",
)
"""The columns of ``eval.csv``."""
