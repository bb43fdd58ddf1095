"""What a policy may return, checked where it returns it, with errors that name it.

Every policy's output passes through :func:`check_output` (for scores, by way of
:meth:`mrpp_agents.policies.protocol.Policy.checked_scores`): the rule policies, the torch policies,
the expert and a user's policy or team function all get the same checks, so a bad return
is a :class:`PolicyOutputError` (a ``ValueError``) naming the policy, the method and the
offending agent or value, at the step it happens, instead of a ``TypeError`` deep in a
wrapper or an action that the env never sees.

A returned mapping ``{agent: value}`` must

* be a mapping (``None``, a list or an array is refused);
* have an entry for every *live* agent (the keys of the observations it was given);
* have no entry for an *unknown* agent: one that is not ``robot_0 … robot_{N-1}``
  (``N`` read from an observation's ``neighbor_mask``; without one, every key outside
  the observations is unknown). As :meth:`mrpp_env.env.MRPPParallelEnv.step` does, an
  entry for a robot that finished earlier in the episode is ignored, whatever its value;
* hold, per live agent, a value of its kind:

  - *scores* (``Policy.scores``): ``(9,)`` numbers (:func:`check_scores`): no NaN, no
    ``+inf``, and not all ``-inf`` (``-inf`` rules an action out; one action at least
    must stay possible);
  - *action* (what ``policy(observations, infos)`` returns to the env): an integer
    ``0..8`` (:func:`mrpp_env.aec.check_action`: no bool, no float);
  - *action or scores* (a team function ``fn(observations, infos)``): a 0-d value is an
    action, anything else scores.

Valid outputs come back unchanged in meaning: scores as float64 ``(9,)`` copies (the
same values), actions as ``int``, an action of a team function as one-hot scores on it.
"""

from __future__ import annotations

import reprlib
from collections.abc import Mapping
from typing import Any

import numpy as np

from mrpp_env.aec import check_action

__all__ = [
    "N_ACTIONS",
    "OUTPUT_KINDS",
    "PolicyOutputError",
    "check_output",
    "check_scores",
    "policy_label",
]

N_ACTIONS: int = 9
"""Actions per robot: 0..7 move along ``n·pi/4`` (world frame), 8 stop."""

OUTPUT_KINDS: dict[str, str] = {
    "scores": "(9,) scores",
    "actions": "an action (an int 0..8)",
    "either": "an action (an int 0..8) or (9,) scores",
}
"""What each kind of output maps an agent to (:func:`check_output`'s ``kind``)."""


class PolicyOutputError(ValueError):
    """A policy returned what the protocol does not allow.

    ``str(error)`` is ``"{owner} {problem}"``: ``owner`` names the policy and its method
    (``"NoneScores.scores()"``, ``"team function 'team'"``, prefixed by the evaluation
    with the spec it was given: ``"policy 'my.py:team': team function 'team'"``);
    ``problem`` starts with ``"returned"`` and names the agent and the value.
    """

    def __init__(self, owner: str, problem: str) -> None:
        super().__init__(owner, problem)  # both in args: the error pickles (worker processes)
        self.owner, self.problem = owner, problem

    def __str__(self) -> str:
        return f"{self.owner} {self.problem}"


def policy_label(policy: Any) -> str:
    """How messages name ``policy``: its class, with its ``name`` when it has one that
    differs (``"TeamFunctionPolicy 'team'"``, ``"TorchPolicy"``)."""
    cls = type(policy).__name__
    name = getattr(policy, "name", None)
    return f"{cls} {name!r}" if isinstance(name, str) and name and name != cls else cls


def _show(value: Any) -> str:
    """A short description of a returned value: ``None``, or its type and short repr."""
    return "None" if value is None else f"a {type(value).__name__} ({reprlib.repr(value)})"


def check_scores(agent: str, value: Any, owner: str = "a policy") -> np.ndarray:
    """One agent's scores as a (9,) float64 copy; :class:`PolicyOutputError` naming
    ``owner`` (who returned them), ``agent`` and the value when they are not (9,)
    numbers, contain NaN or ``+inf``, or are all ``-inf``.
    """
    try:
        scores = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise PolicyOutputError(
            owner, f"returned {_show(value)} for agent {agent!r}, not ({N_ACTIONS},) scores"
        ) from None
    if scores.shape != (N_ACTIONS,):
        raise PolicyOutputError(
            owner,
            f"returned scores of shape {scores.shape} for agent {agent!r} "
            f"({reprlib.repr(value)}), not shape ({N_ACTIONS},)",
        )
    if np.isnan(scores).any():
        raise PolicyOutputError(owner, f"returned scores with NaN for agent {agent!r}: {scores}")
    if np.isposinf(scores).any():
        raise PolicyOutputError(
            owner,
            f"returned scores with +inf for agent {agent!r}: {scores} (scores must be finite; "
            "-inf rules an action out)",
        )
    if np.isneginf(scores).all():
        raise PolicyOutputError(
            owner,
            f"returned scores that are all -inf for agent {agent!r} (at least one action "
            "needs a finite score)",
        )
    return scores


def _action(agent: str, value: Any, owner: str) -> int:
    try:
        return check_action(agent, value, N_ACTIONS)
    except ValueError:
        raise PolicyOutputError(
            owner, f"returned action {value!r} for agent {agent!r}, not an int in 0..8"
        ) from None


def _action_or_scores(agent: str, value: Any, owner: str) -> np.ndarray:
    try:
        scalar = np.ndim(value) == 0
    except ValueError:  # a ragged sequence: not scores either, check_scores says so
        scalar = False
    if not scalar:
        return check_scores(agent, value, owner)
    one_hot = np.zeros(N_ACTIONS, dtype=np.float64)
    one_hot[_action(agent, value, owner)] = 1.0
    return one_hot


_CHECKS = {"scores": check_scores, "actions": _action, "either": _action_or_scores}


def _robot_count(observations: Mapping[str, Any]) -> int | None:
    """``N`` from an observation's ``neighbor_mask``, or None when it has none."""
    try:
        first = next(iter(observations.values()))
        return int(np.asarray(first["neighbor_mask"]).shape[0])
    except (StopIteration, KeyError, TypeError, IndexError):
        return None


def check_output(
    out: Any, observations: Mapping[str, Any], owner: str, kind: str = "scores"
) -> dict[str, Any]:
    """``out``, a policy's ``{agent: value}`` for ``observations``' live agents, checked
    (see the module docstring).

    Args:
        out: what the policy returned.
        observations: the live agents' observations it was given (their keys are the
            live agents).
        owner: the policy and method, for messages (``"MyPolicy.scores()"``).
        kind: ``"scores"``, ``"actions"`` or ``"either"`` (:data:`OUTPUT_KINDS`).

    Returns:
        ``{agent: value}`` for every live agent, in the observations' order: (9,)
        float64 scores (kinds ``"scores"`` and ``"either"``) or ``int`` actions.

    Raises:
        PolicyOutputError: ``out`` is not a mapping, lacks a live agent, names an
            unknown agent, or holds a bad value; the message names ``owner``, the
            agent and the value.
    """
    if not isinstance(out, Mapping):
        raise PolicyOutputError(
            owner, f"returned {_show(out)}, not a dict agent -> {OUTPUT_KINDS[kind]}"
        )
    live = list(observations)
    n = _robot_count(observations)
    known = set(live) if n is None else {f"robot_{i}" for i in range(n)} | set(live)
    unknown = [key for key in out if key not in known]
    if unknown:
        what = OUTPUT_KINDS[kind]
        raise PolicyOutputError(
            owner,
            f"returned {what} for unknown agent(s) {unknown} (the first: {out[unknown[0]]!r}); "
            f"the live agents are {live}",
        )
    missing = [agent for agent in live if agent not in out]
    if missing:
        raise PolicyOutputError(
            owner,
            f"returned nothing for live agent(s) {missing}: every live agent needs "
            f"{OUTPUT_KINDS[kind]} (live agents: {live})",
        )
    check = _CHECKS[kind]
    return {agent: check(agent, out[agent], owner) for agent in live}
