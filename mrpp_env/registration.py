"""Registration of the env with PettingZoo's registry (``pettingzoo.make``)."""

from __future__ import annotations

from pettingzoo import aec_registry, parallel_registry, register

ENV_ID: str = "mrpp/MRPP-v0"
"""PettingZoo id of the env, for ``pettingzoo.make("parallel"|"aec", ENV_ID, **overrides)``."""


def register_envs() -> None:
    """Register :data:`ENV_ID` in both PettingZoo registries (idempotent)."""
    if ENV_ID not in parallel_registry:
        register("parallel", ENV_ID, entry_point="mrpp_env.env:parallel_env")
    if ENV_ID not in aec_registry:
        register("aec", ENV_ID, entry_point="mrpp_env.env:env")
