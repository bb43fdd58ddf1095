"""The package's exceptions, in a leaf module (it imports nothing of ``mrpp_env``), so
that every module that raises one can import it at top level: world generation
(:mod:`mrpp_env.world`), its up-front limits (:mod:`mrpp_env.limits`) and the layout
check (:mod:`mrpp_env.layout_check`). Both are ``ValueError`` subclasses and are
exported as ``mrpp_env.WorldGenerationError`` and ``mrpp_env.LayoutError``."""

from __future__ import annotations


class WorldGenerationError(ValueError):
    """The configuration cannot be satisfied within the allowed attempts."""


class LayoutError(ValueError):
    """A :class:`mrpp_env.WorldLayout` that is malformed or physically impossible under a
    config (see :mod:`mrpp_env.layout_check`); the message names the robot or obstacle."""
