"""Registration of the env with PettingZoo's registry (``pettingzoo.make``) and of its
single-agent team view with Gymnasium's (``gymnasium.make``)."""

from __future__ import annotations

import gymnasium
from pettingzoo import aec_registry, parallel_registry, register

ENV_ID: str = "mrpp/MRPP-v0"
"""PettingZoo id of the env, for ``pettingzoo.make("parallel"|"aec", ENV_ID, **overrides)``."""


TEAM_ENV_ID: str = "mrpp/MRPPTeam-v0"
"""Gymnasium id of :class:`mrpp_env.team_env.MRPPTeamEnv`, for
``gymnasium.make(TEAM_ENV_ID, **overrides)``."""


def register_envs() -> None:
    """Register :data:`ENV_ID` in both PettingZoo registries and :data:`TEAM_ENV_ID` in
    Gymnasium's (idempotent)."""
    if ENV_ID not in parallel_registry:
        register("parallel", ENV_ID, entry_point="mrpp_env.env:parallel_env")
    if ENV_ID not in aec_registry:
        register("aec", ENV_ID, entry_point="mrpp_env.env:env")
    if TEAM_ENV_ID not in gymnasium.registry:
        gymnasium.register(TEAM_ENV_ID, entry_point="mrpp_env.team_env:MRPPTeamEnv")
