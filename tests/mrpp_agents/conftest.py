"""Fixtures of the agents' tests (defined in :mod:`checkpoint_support`)."""

from checkpoint_support import net  # noqa: F401
