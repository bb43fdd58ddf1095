"""Pool workers never outlive their parent: SIGKILL of ``generate_dataset``'s,
``evaluate``'s or the bench harness's main process ends its workers at once
(:mod:`mrpp_env.processes`), so none computes beside a rerun."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

SCRIPTS = {
    "generate": (
        "import mrpp_env\n"
        "from mrpp_env.datasets import generate_dataset\n"
        "generate_dataset('simple-grid', 8000, {out!r}, workers=2,\n"
        "    base_config=mrpp_env.EnvConfig(n_robots=5, n_obstacles=10),\n"
        "    snapshots_per_shard=4000, progress=False)\n"
    ),
    "evaluate": (
        "from mrpp_agents.evaluation.closed_loop import evaluate\n"
        "evaluate('greedy-safe', maps=400, workers=2, progress=False)\n"
    ),
}


def _children(pid: int) -> set[int]:
    """Live (non-zombie) processes whose parent is ``pid`` (Linux /proc)."""
    found = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            found.add(int(stat.parent.name))
    return found


def _threads(pid: int) -> int:
    return len(list(Path(f"/proc/{pid}/task").glob("*")))


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("job", sorted(SCRIPTS))
def test_pool_workers_exit_when_the_main_process_is_killed(job, tmp_path) -> None:
    """SIGKILL of the main process while its 2 pool workers are busy (many seconds of
    work each): once armed, they must exit within seconds."""
    if job == "evaluate":
        pytest.importorskip("torch")
    script = SCRIPTS[job].format(out=str(tmp_path / "data"))
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    main = subprocess.Popen([sys.executable, "-c", script], env=env)
    workers: set[int] = set()
    try:
        # armed: a worker runs its watchdog thread once its imports and initializer are
        # done (under load that takes seconds). The children are listed afresh each
        # time: the one-thread resource tracker can be a child before the second worker
        # is (on a loaded machine), and must not stand in for it.
        deadline = time.monotonic() + 180
        while len(workers) < 2 and time.monotonic() < deadline and main.poll() is None:
            time.sleep(0.2)
            workers = {w for w in _children(main.pid) if _threads(w) >= 2}
        assert len(workers) >= 2, "the pool's workers did not start"
        time.sleep(1.0)  # inside their first task
        assert all(_alive(w) for w in workers)
        os.kill(main.pid, signal.SIGKILL)
        main.wait(timeout=30)
        deadline = time.monotonic() + 10
        while any(_alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [w for w in workers if _alive(w)], "pool workers outlived their parent"
    finally:
        if main.poll() is None:
            main.kill()
        for worker in workers:  # only the processes this test started
            if _alive(worker):
                os.kill(worker, signal.SIGKILL)
