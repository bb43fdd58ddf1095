"""Fixtures of the RL tests (defined in :mod:`rl_support`)."""

from rl_support import (  # noqa: F401
    bc_model,
    bc_net,
    bc_state,
    e2e_run,
    one_torch_thread,
    runs,
    trace,
    warmup_run,
)
