"""The action check both forms of the env apply, and the AEC form.

* :func:`check_action` -- one action value of one agent: an integer (Python, numpy, or a
  0-d integer array; never a bool, a float or NaN) in ``0..n_actions-1``, else a
  ``ValueError`` naming the agent and the value. :class:`mrpp_env.env.MRPPParallelEnv`
  applies it to every live agent's action of a step.
* :class:`MRPPAECEnv` -- PettingZoo's ``parallel_to_aec`` wrapper that applies it at each
  agent's own turn. :func:`mrpp_env.env.env` builds it; :mod:`mrpp_env.env` re-exports
  both names.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pettingzoo.utils.conversions import parallel_to_aec_wrapper

__all__ = ["MRPPAECEnv", "check_action"]


def check_action(agent: str, value: Any, n_actions: int) -> int:
    """Validate one action value: an integer (Python, numpy, or 0-d integer array)."""
    raw = value
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]
    integer = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    if not integer:
        kind = "NaN" if isinstance(value, float) and math.isnan(value) else "not an integer"
        raise ValueError(f"action for agent {agent!r} is {kind}: {raw!r}")
    if not 0 <= int(value) < n_actions:
        raise ValueError(f"action for agent {agent!r} out of range 0..{n_actions - 1}: {raw!r}")
    return int(value)


class MRPPAECEnv(parallel_to_aec_wrapper):
    """The AEC form of :class:`MRPPParallelEnv`: PettingZoo's ``parallel_to_aec``
    wrapper, except that each agent's action is validated at that agent's own ``step``.

    The stock wrapper only collects actions and hands them to the parallel env when the
    last agent of a cycle acts, so a bad action of ``robot_2`` would surface at
    ``robot_4``'s turn, and, left in the collected actions, again at every later step
    until ``reset``. Here a bad value raises ``ValueError`` naming the agent at once and
    changes nothing (the agent may retry). A finished (dead) agent's only valid action is
    ``None``; anything else raises ``ValueError`` too. Use :func:`env` to build it.
    """

    def step(self, action: Any) -> None:
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            if action is not None:
                raise ValueError(
                    f"action for agent {agent!r} is {action!r}, but the agent has finished: "
                    "its only valid action is None"
                )
        else:
            check_action(agent, action, self.env.config.n_actions)
        super().step(action)
