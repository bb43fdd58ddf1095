"""One writer per bench folder: :func:`bench_lock` holds ``OUT/.lock`` for a run.

The lock is an exclusive ``fcntl.flock`` on ``OUT/.lock`` (released by the kernel when
the holder exits, even on SIGKILL, so a stale file never blocks); while held the file
says who holds it: ``{"pid", "host", "started"}`` (JSON). A second ``mrpp bench`` on the
same folder fails at once with :class:`BenchLockedError`, naming the folder and the
holder, before it reads or writes anything there.
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

LOCK_FILE = ".lock"
"""The lock file's name inside the bench folder."""


class BenchLockedError(ValueError):
    """The bench folder is held by another run (the CLI prints it as one line, exit 2)."""


def _holder(path: Path) -> str:
    try:
        info = json.loads(path.read_text(encoding="utf-8")[:4096])
        return f"pid {info['pid']} on {info['host']}, started {info['started']}"
    except (OSError, ValueError, KeyError, TypeError):
        return "holder unknown"


@contextmanager
def bench_lock(root: str | os.PathLike) -> Iterator[Path]:
    """Hold the lock of bench folder ``root`` (created) for the ``with`` block.

    Raises:
        BenchLockedError: another process holds it (``"--out ROOT is in use by
            another mrpp bench (pid P on HOST, started T) ..."``).
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    path = root / LOCK_FILE
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise BenchLockedError(
                f"--out {root} is in use by another mrpp bench ({_holder(path)}): wait for "
                "it to finish, or choose another --out"
            ) from None
        stamp = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(stamp) + "\n").encode(), 0)
        yield path
    finally:
        os.close(fd)  # releases the lock


__all__ = ["LOCK_FILE", "BenchLockedError", "bench_lock"]
