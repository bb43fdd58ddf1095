"""Worker processes that never outlive their parent.

A pool worker of ``mrpp generate``, ``mrpp evaluate --workers`` or ``mrpp bench
--workers`` whose main process is killed (SIGKILL, an out-of-memory kill, a closed
terminal) would otherwise run on, computing results nobody reads and competing with the
rerun. :func:`end_with_parent` is the pool initializer that prevents it.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time

__all__ = ["PARENT_POLL_SECONDS", "end_with_parent"]

PARENT_POLL_SECONDS = 0.5
"""How often a worker's watchdog thread checks that its parent is alive, in seconds."""
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def end_with_parent(parent: int) -> None:
    """End this process when process ``parent`` dies (call it first in a pool initializer,
    with the parent's ``os.getpid()``).

    Linux: ``PR_SET_PDEATHSIG`` makes the kernel send SIGKILL at the parent's death.
    Everywhere: a daemon thread polls ``os.getppid()`` (a dead parent's children are
    re-parented, so it changes) and calls ``os._exit``.
    """
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # no libc prctl: the thread below suffices
            pass
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_SECONDS)
        os._exit(1)

    threading.Thread(target=watch, name="mrpp-parent-watchdog", daemon=True).start()
