"""The settings of one fine-tuning run (:class:`FinetuneConfig`) and the names of its
output files; see :mod:`mrpp_agents.rl.finetune` for the protocol."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

import torch

import mrpp_env
from mrpp_env._util.validation import check_choice, check_float, check_int, check_int_tuple
from mrpp_env.team_env import TEAM_REWARDS

VEC_ENVS: tuple[str, ...] = ("dummy", "subproc")
"""``"dummy"``: the ``n_envs`` team envs step in this process (SB3's ``DummyVecEnv``);
``"subproc"``: one process each (``SubprocVecEnv``, ``forkserver``), which pays off
when the env, not the policy, is the cost (many cores, a GPU policy)."""

ADVANTAGES: tuple[str, ...] = ("robot", "team")
"""``"robot"``: :class:`~mrpp_agents.rl.robot_ppo.RobotPPO` (each robot's own reward,
per-robot critic and GAE); ``"team"``: SB3's PPO on the team reward."""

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


BC_KL = 1.0
"""The default ``FinetuneConfig.bc_kl`` with per-robot advantages (measured in
``results/finetune_gain/REPORT.md``, shown in ``docs/results/finetune_gain.md``)."""

_OWNER = "FinetuneConfig"


@dataclass(frozen=True)
class FinetuneConfig:
    """Every setting of a fine-tuning run (stored in ``config.json``).

    PPO: ``n_envs`` teams × ``n_steps`` steps per rollout, ``n_epochs`` passes of
    minibatches of ``batch_size`` team steps, ``learning_rate``, ``gamma``,
    ``gae_lambda``, ``clip_range``, ``ent_coef``, ``vf_coef``, ``max_grad_norm``,
    ``target_kl`` (``None``: no early stop), ``advantages`` (:data:`ADVANTAGES`),
    ``vec_env`` (:data:`VEC_ENVS`; the same seed gives the same run with either).
    Policy: ``freeze_encoder`` (default ``False``: the CNN encoder trains too, held by
    the ``bc_kl`` anchor), ``value_hidden``, ``critic_warmup`` (rollouts),
    ``temperature`` (of the trained stochastic policy ``softmax(logits / τ)``; the
    deployed argmax does not depend on it; needs ``advantages="robot"`` unless 1:
    :class:`~mrpp_agents.rl.robot_ppo.RobotGNNPolicy`), ``bc_kl`` (weight of a
    KL(π_BC ‖ π) term that anchors the actor to the init's BC policy, 0: off; needs
    ``advantages="robot"``: :class:`~mrpp_agents.rl.robot_ppo.RobotPPO`; ``None``
    (default) means :data:`BC_KL` with ``advantages="robot"`` and 0 with ``"team"``,
    resolved when the config is made; configs stored before the field read as 0).
    ``shield_rollouts``: roll out inside the safe execution that validation and
    evaluation use (:mod:`mrpp_agents.rl.shield`; needs ``advantages="robot"``);
    ``None`` (default) means on with ``advantages="robot"`` and off with ``"team"``,
    resolved when the config is made (``config.json`` stores the bool). Env:
    ``map_type``, ``team_reward``, ``env_overrides`` (:class:`mrpp_env.EnvConfig`
    fields; given as a mapping or ``(key, value)`` pairs, stored immutably as pairs
    sorted by key, list values turned into tuples). Validation: every ``eval_every``
    team steps on ``eval_maps`` worlds of ``eval_seed``, with ``safety``.
    ``threads``: torch threads of the run (default 1, as ``mrpp evaluate``; 0 leaves
    torch's setting). Runs are reproducible for a given thread count; another count
    changes float rounding, and over a run the sampled episodes (run directories made
    before the field read as 0, which is what they ran with).
    ``config.json`` stores :meth:`to_json` (``env_overrides`` as a JSON object).
    """

    timesteps: int = 12_288
    n_envs: int = 4
    vec_env: str = "dummy"
    n_steps: int = 128
    batch_size: int = 64
    n_epochs: int = 4
    learning_rate: float = 2e-4
    gamma: float = 0.9
    gae_lambda: float = 0.95
    clip_range: float = 0.1
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_kl: float | None = 0.02
    freeze_encoder: bool = False
    value_hidden: tuple[int, ...] = (256, 256)
    critic_warmup: int = 2
    temperature: float = 1.0
    bc_kl: float | None = None
    advantages: str = "robot"
    shield_rollouts: bool | None = None
    map_type: str = "complex"
    team_reward: str = "sum"
    env_overrides: tuple[tuple[str, Any], ...] = ()
    eval_every: int = 2048
    eval_maps: int = 20
    eval_seed: int = 1
    safety: bool = True
    seed: int = 0
    device: str = "cpu"
    threads: int = 1

    def __post_init__(self) -> None:
        if self.bc_kl is None:
            object.__setattr__(self, "bc_kl", BC_KL if self.advantages == "robot" else 0.0)
        positive = ("timesteps", "n_envs", "n_steps", "batch_size", "n_epochs")
        for name in (*positive, "eval_every", "eval_maps"):
            check_int(_OWNER, name, getattr(self, name), 1)
        for name in ("critic_warmup", "seed", "eval_seed", "threads"):
            check_int(_OWNER, name, getattr(self, name), 0)
        for name in ("learning_rate", "clip_range", "max_grad_norm", "temperature"):
            check_float(_OWNER, name, getattr(self, name))
        for name in ("ent_coef", "vf_coef", "bc_kl"):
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
        check_choice(_OWNER, "vec_env", self.vec_env, VEC_ENVS)
        if self.shield_rollouts is None:
            object.__setattr__(self, "shield_rollouts", self.advantages == "robot")
        if not isinstance(self.shield_rollouts, bool):
            raise ValueError(
                "FinetuneConfig.shield_rollouts must be a bool or None, got "
                f"{self.shield_rollouts!r}"
            )
        if self.shield_rollouts and self.advantages != "robot":
            raise ValueError(
                "FinetuneConfig.shield_rollouts=True needs advantages='robot' (the shield's "
                f"masks are per robot), got advantages={self.advantages!r}"
            )
        if self.temperature != 1.0 and self.advantages != "robot":
            raise ValueError(
                "FinetuneConfig.temperature != 1 needs advantages='robot', got "
                f"temperature={self.temperature}, advantages={self.advantages!r}"
            )
        if self.bc_kl != 0.0 and self.advantages != "robot":
            raise ValueError(
                "FinetuneConfig.bc_kl != 0 needs advantages='robot', got "
                f"bc_kl={self.bc_kl}, advantages={self.advantages!r}"
            )
        check_choice(_OWNER, "team_reward", self.team_reward, TEAM_REWARDS)
        if self.device.startswith("cuda") and not torch.cuda.is_available():
            raise ValueError(f"FinetuneConfig.device={self.device!r} but CUDA is not available")
        object.__setattr__(self, "env_overrides", _override_pairs(self.env_overrides))
        self.env_config()  # validates map_type and env_overrides (EnvConfig's errors)

    def env_config(self) -> mrpp_env.EnvConfig:
        """The training env's config (no expert labels: RL does not need them)."""
        return mrpp_env.EnvConfig().replace(
            **{**dict(self.env_overrides), "map_type": self.map_type, "expert_labels": False}
        )

    def to_json(self) -> dict[str, Any]:
        """JSON-able fields (``env_overrides`` as an object), inverse of :meth:`from_json`."""
        return {**asdict(self), "env_overrides": dict(self.env_overrides)}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> FinetuneConfig:
        """From ``config.json``'s ``"finetune"`` (unknown keys are an error)."""
        unknown = sorted(set(data) - {f.name for f in fields(cls)})
        if unknown:
            raise ValueError(f"FinetuneConfig has no field(s) {unknown}")
        # runs written before these options existed trained on raw rollouts, unanchored,
        # with torch's own thread count
        return cls(**{"shield_rollouts": False, "bc_kl": 0.0, "threads": 0, **data})


def _frozen(value: Any) -> Any:
    """JSON lists back to tuples (EnvConfig's tuple fields want tuples; hashable)."""
    return tuple(_frozen(v) for v in value) if isinstance(value, list | tuple) else value


def _override_pairs(overrides: Any) -> tuple[tuple[str, Any], ...]:
    """``env_overrides`` as sorted ``(key, value)`` pairs, from a mapping or pairs."""
    if isinstance(overrides, Mapping):
        items = list(overrides.items())
    else:
        try:
            items = [tuple(pair) for pair in overrides]
        except TypeError:
            items = None
        if items is None or any(len(pair) != 2 for pair in items):
            raise ValueError(
                "FinetuneConfig.env_overrides must be a mapping (or (key, value) pairs) of "
                f"EnvConfig fields, got {overrides!r}"
            )
    keys = [k for k, _ in items]
    bad = [k for k in keys if not isinstance(k, str)]
    if bad or len(set(keys)) != len(keys):
        raise ValueError(
            "FinetuneConfig.env_overrides needs distinct EnvConfig field names as keys, "
            f"got {keys!r}"
        )
    return tuple(sorted((k, _frozen(v)) for k, v in items))


RESUMABLE: dict[str, str] = {
    "vec_env": "how the team envs are stepped (same episodes either way)",
    "timesteps": "a new total budget of team steps (extends or shortens the run)",
    "device": "where the resumed run computes (recorded; not bit-reproducible across devices)",
    "threads": "torch threads of the resumed run (recorded; float rounding differs by count)",
}
"""The :class:`FinetuneConfig` fields a resume may change, and what that means."""
