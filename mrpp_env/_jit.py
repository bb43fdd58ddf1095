"""The one numba decorator of the package: cached where possible, announced when it compiles.

:func:`njit` is ``numba.njit(cache=True)`` with two additions:

* *No writable cache.* numba caches compiled kernels in ``__pycache__`` beside the
  source, or, when the package directory is not writable (a site-packages install
  owned by root), in the user-wide cache (``~/.cache/numba``, or ``NUMBA_CACHE_DIR``
  when set). When neither is writable, ``numba.njit(cache=True)`` raises
  ``RuntimeError: cannot cache function …: no locator available`` at import time; here
  the kernel is then compiled without caching (every process compiles again) and the
  compile notice says so.
* *Compile notice.* The first time in a process that a kernel of ``mrpp_env`` is
  compiled rather than loaded from the cache, one ``WARNING`` is logged on the
  ``"mrpp_env"`` logger (Python prints it to stderr unless logging is configured), so
  the first ``reset()`` after an install does not sit silent for seconds. Nothing is
  logged when every kernel comes from the cache.

Kernels take their output and work arrays from the caller (no allocation inside a
kernel): numba's array constructors pull in its error-message machinery, several
seconds of compilation at the first reset, for arrays numpy allocates just as fast.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import numba
from numba.core import event

logger = logging.getLogger("mrpp_env")

UNCACHED: list[str] = []
"""Qualified names of the kernels compiled without a cache (no writable cache dir)."""

COMPILE_NOTICE: str = (
    "mrpp_env: compiling numba kernels (first use after an install or upgrade; about "
    "5-20 s, once){cache}"
)


class _CompileNotice(event.Listener):
    """Logs :data:`COMPILE_NOTICE` once, at the first compile of an mrpp_env kernel."""

    def __init__(self) -> None:
        self.fired = False

    def on_start(self, ev: event.Event) -> None:
        if self.fired:
            return
        dispatcher = ev.data.get("dispatcher") if isinstance(ev.data, dict) else None
        module = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
        if not module.startswith("mrpp_env"):
            return
        self.fired = True
        cache = (
            "; no writable cache directory, so every process compiles them again "
            "(set NUMBA_CACHE_DIR to a writable directory to cache them)"
            if UNCACHED
            else "; they are cached for later runs"
        )
        logger.warning(COMPILE_NOTICE.format(cache=cache))

    def on_end(self, ev: event.Event) -> None:
        pass


_NOTICE = _CompileNotice()
event.register("numba:compile", _NOTICE)


def njit(func: Callable[..., Any] | None = None, **options: Any) -> Any:
    """``numba.njit(cache=True, **options)``, without the cache where none is writable.

    Usable as ``@njit`` or ``@njit(inline="always")``.
    """

    def wrap(f: Callable[..., Any]) -> Any:
        try:
            return numba.njit(cache=True, **options)(f)
        except RuntimeError as err:  # numba: "cannot cache function …: no locator available"
            if "no locator available" not in str(err):
                raise
            UNCACHED.append(f"{f.__module__}.{f.__qualname__}")
            return numba.njit(cache=False, **options)(f)

    return wrap if func is None else wrap(func)
