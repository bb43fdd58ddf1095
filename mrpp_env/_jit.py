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

* *Stale callees.* numba invalidates a cached kernel when *its own* source file
  changes, not when a kernel it calls in another file does (a known numba limitation),
  so after an edit or an in-place upgrade a cached caller could keep the old callee's
  machine code. At import, :func:`refresh_cache` therefore fingerprints the ``.py``
  files of ``mrpp_env`` that define kernels (SHA-256 of paths and contents, a few ms) and, when
  the fingerprint differs from the one recorded in ``mrpp_env/__pycache__/
  numba_sources.sha256``, deletes the package's cached kernels (``*.nbi`` / ``*.nbc``
  under its ``__pycache__`` folders) before any is loaded; they are compiled once
  again. Where the package directory is not writable (numba then caches in the
  user-wide directory), nothing is deleted: set ``NUMBA_CACHE_DIR`` to a fresh
  directory after an upgrade there.

Kernels take their output and work arrays from the caller (no allocation inside a
kernel): numba's array constructors pull in its error-message machinery, several
seconds of compilation at the first reset, for arrays numpy allocates just as fast.
"""

from __future__ import annotations

import hashlib
import logging
import os
from collections.abc import Callable
from pathlib import Path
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

PACKAGE_DIR = Path(__file__).resolve().parent
FINGERPRINT_FILE = "numba_sources.sha256"
"""Name of the file in ``<package>/__pycache__`` that records the sources' fingerprint."""


def source_fingerprint(root: Path) -> str:
    """SHA-256 (hex) over the relative path and bytes of every ``.py`` file under ``root``
    that defines kernels (imports this module: ``_jit import``), so editing a file
    without kernels recompiles nothing."""
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        source = path.read_bytes()
        if b"_jit import" not in source:
            continue
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(b"\0")
        digest.update(source)
    return digest.hexdigest()


def refresh_cache(root: Path = PACKAGE_DIR) -> bool:
    """Delete the numba cache files under ``root`` when its sources changed since the
    fingerprint was recorded (module docstring, *Stale callees*). Returns whether it
    deleted them; ``False`` (and nothing changed) where ``root`` is not writable."""
    marker = root / "__pycache__" / FINGERPRINT_FILE
    fingerprint = source_fingerprint(root)
    try:
        if marker.is_file() and marker.read_text().strip() == fingerprint:
            return False
        for cached in [*root.rglob("__pycache__/*.nbi"), *root.rglob("__pycache__/*.nbc")]:
            cached.unlink(missing_ok=True)
        marker.parent.mkdir(exist_ok=True)
        tmp = marker.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(fingerprint + "\n")
        tmp.replace(marker)
    except OSError:  # a read-only install: numba uses the user-wide cache instead
        return False
    return True


refresh_cache()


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
