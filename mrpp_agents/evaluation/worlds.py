"""The evaluation worlds and the episode loop of one process.

:func:`evaluation_layouts` (map ``m`` of seed ``s``, never a training world),
:func:`wrap_safety` / :func:`build_policy` (the safety layer, never around the expert),
:func:`run_on_layouts` (one episode per world, with per-step and per-episode
callbacks) and :func:`validation_score` (how fine-tuning and DAgger rank their
validations). The choices are documented in :mod:`mrpp_agents.evaluation.closed_loop`;
the worker processes that run them in parallel: :mod:`mrpp_agents.evaluation.workers`;
torch's threads for a block: :func:`mrpp_agents.runs.runtime.torch_threads`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np

import mrpp_env
from mrpp_agents.policies.output import check_output, policy_label
from mrpp_agents.policies.protocol import ExpertPolicy, Policy
from mrpp_agents.policies.registry import PolicySpec, resolve_policy
from mrpp_agents.policies.safety import SafeSequentialPolicy
from mrpp_env.metrics import EpisodeRecord


def validation_score(success_rate: float, flowtime_increase: float) -> tuple[float, float]:
    """The order in which closed-loop validations are ranked (larger is better): success
    rate first, then lower flowtime increase (``nan``/``inf``, no robot succeeded: last).
    RL fine-tuning and DAgger keep the checkpoint with the largest score as ``best.pt``."""
    ft = flowtime_increase
    return (success_rate, -ft if math.isfinite(ft) else -math.inf)


EVAL_STREAM = 100
"""Second entropy word of every evaluation world's generator (data sets use 0..3)."""

EXPERT_NOTE = (
    "the expert is never wrapped by the safety layer: it is the reference row (as in the "
    "paper) and plans without its teammates, so its collisions are counted as they happen"
)


def evaluation_layouts(
    config: mrpp_env.EnvConfig, maps: int, seed: int = 0, first: int = 0
) -> list[mrpp_env.WorldLayout]:
    """Worlds ``first .. first+maps-1`` of the evaluation with ``seed``."""
    return [
        mrpp_env.generate_world(config, np.random.default_rng([seed, EVAL_STREAM, m]))
        for m in range(first, first + maps)
    ]


def policy_env_config(policy: Policy, config: mrpp_env.EnvConfig) -> mrpp_env.EnvConfig:
    """``config`` with the fields the policy's network needs (``env_overrides`` of the
    policy or of the policies it wraps, e.g. a run's ``trail_length`` or
    ``memory_scale``), checked against
    the network's ``in_channels``.

    Raises:
        ValueError: ``config`` sets such a field to another non-default value, or the
            network reads another number of map channels than ``config`` gives (naming
            the fields and values).
    """
    inner: Any = policy
    while inner is not None and not hasattr(inner, "env_overrides"):
        inner = getattr(inner, "policy", None)
    if inner is None:
        return config
    defaults = mrpp_env.EnvConfig()
    for key, value in inner.env_overrides.items():
        given = getattr(config, key)
        if given != value and given != getattr(defaults, key):
            raise ValueError(
                f"EnvConfig.{key}={given!r}, but the policy was trained with {key}={value!r}"
            )
        config = config.replace(**{key: value})
    channels = getattr(getattr(inner, "net", None), "in_channels", None)
    if channels is not None and channels != config.map_channels:
        raise ValueError(
            f"the policy's network reads {channels} local-map channels, the env gives "
            f"{config.map_channels} (EnvConfig {config.channel_fields()}): give the "
            "fields it was trained with (--env trail_length=T, --env memory_scale=S)"
        )
    return config


def wrap_safety(
    policy: Policy, config: mrpp_env.EnvConfig, safety: bool
) -> tuple[Policy, bool, str | None]:
    """``(policy to run, safety layer applied, note)`` for ``policy``
    (:mod:`mrpp_agents.evaluation.closed_loop`, "Safety layer")."""
    if not safety:
        return policy, False, None
    if isinstance(policy, ExpertPolicy):
        return policy, False, EXPERT_NOTE
    if isinstance(policy, SafeSequentialPolicy):
        return policy, True, None
    return SafeSequentialPolicy(policy, config), True, None


def build_policy(
    spec: PolicySpec, config: mrpp_env.EnvConfig, safety: bool = True, device: str = "cpu"
) -> Policy:
    """The policy named by ``spec`` (:func:`~mrpp_agents.policies.registry.resolve_policy`), inside
    the safety layer when ``safety`` (never the expert)."""
    return wrap_safety(resolve_policy(spec, config, device), config, safety)[0]


class _Checked:
    """Team-policy wrapper that checks every action dict the policy returns (against the
    live agents: :func:`~mrpp_agents.policies.output.check_output`, naming the policy's
    ``__call__``) and reports every executed team step to ``on_step``. Only a policy
    that overrides ``__call__`` or ``act`` is checked here: the stock path takes the
    argmax of scores :meth:`~mrpp_agents.policies.protocol.Policy.checked_scores` already checked,
    so checking its actions again would only add work to every team step."""

    def __init__(self, policy: Policy, on_step: Callable[[], None] | None) -> None:
        self.policy = policy
        self.on_step = on_step
        self.owner = f"{policy_label(policy)}.__call__()"
        kind = type(policy)
        self.check = not (
            isinstance(policy, Policy)
            and kind.__call__ is Policy.__call__
            and kind.act is Policy.act
        )

    def __call__(self, observations, infos):
        actions = self.policy(observations, infos)
        if self.check:
            actions = check_output(actions, observations, self.owner, "actions")
        if self.on_step is not None:
            self.on_step()
        return actions


def run_on_layouts(
    policy: Policy,
    config: mrpp_env.EnvConfig,
    layouts: list[mrpp_env.WorldLayout],
    on_step: Callable[[], None] | None = None,
    on_episode: Callable[[EpisodeRecord], None] | None = None,
) -> list[EpisodeRecord]:
    """One episode of ``policy`` (reset before each) per world, in order, in this process.

    ``on_step()`` is called after every team step and ``on_episode(record)`` after every
    episode (progress reporting; both optional). A
    :class:`~mrpp_agents.policies.safety.SafeSequentialPolicy`'s episode report
    (:meth:`~mrpp_agents.policies.safety.SafeSequentialPolicy.end_episode`: holds and
    deadlocks) goes into each record's ``execution``.

    Raises:
        PolicyOutputError: the policy returned a bad action dict or bad scores
            (:mod:`mrpp_agents.policies.output`), naming its class and method.
    """
    env = mrpp_env.parallel_env(config)
    runner = _Checked(policy, on_step)
    records = []
    for layout in layouts:
        policy.reset()
        record = mrpp_env.run_episode(env, runner, options={"layout": layout}).record
        if isinstance(policy, SafeSequentialPolicy):
            record = dataclasses.replace(record, execution=policy.end_episode())
        records.append(record)
        if on_episode is not None:
            on_episode(record)
    return records
