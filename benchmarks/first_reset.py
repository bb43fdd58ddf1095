"""Time of the first ``reset()`` in a fresh interpreter, cold (no numba cache) and warm.

Each measurement runs in a new Python process: ``import mrpp_env``, build the default
env (15 robots, 30 obstacles, visibility expert, labels on), ``reset(seed=0)`` and one
``step``. The clock covers the import, the construction, the reset and the step.

* cold: ``NUMBA_CACHE_DIR`` points to a new, empty directory, so every kernel is
  compiled (as after a fresh install; numba then writes its cache there);
* warm: a new process with the same ``NUMBA_CACHE_DIR``: the kernels load from it.

Wall and CPU seconds are printed per run, with the 1-minute load average (the machine
may be shared: CPU seconds show the work, wall seconds what a user waits). The target,
cold first reset <= 10 s wall, is reported as met / not met; the exit code is 0 unless a
run crashes.

    python benchmarks/first_reset.py [--repeats 3] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

TARGET_COLD_S = 10.0

_CHILD = r"""
import json, time
t0, c0 = time.perf_counter(), time.process_time()
import mrpp_env
env = mrpp_env.parallel_env()
_, infos = env.reset(seed=0)
env.step({a: infos[a]["expert_action"] for a in env.agents})
print(json.dumps({"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}))
"""


def _run(cache_dir: str) -> dict[str, float]:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    done = subprocess.run(
        [sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, check=True
    )
    out = json.loads(done.stdout.strip().splitlines()[-1])
    out["compile_notice"] = "compiling numba kernels" in done.stderr
    out["load_1min"] = os.getloadavg()[0]
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=1, help="cold/warm pairs (default 1)")
    parser.add_argument("--json", type=Path, default=None, help="also write the runs here")
    args = parser.parse_args(argv)
    runs = []
    for r in range(args.repeats):
        with tempfile.TemporaryDirectory(prefix="mrpp-numba-") as cache:
            for kind in ("cold", "warm"):
                result = {"kind": kind, "repeat": r, **_run(cache)}
                runs.append(result)
                print(
                    f"{kind:4s} #{r}: wall {result['wall_s']:6.2f} s  cpu {result['cpu_s']:6.2f} s"
                    f"  compile notice: {'yes' if result['compile_notice'] else 'no '}"
                    f"  load {result['load_1min']:.1f}",
                    flush=True,
                )
    cold = min(x["wall_s"] for x in runs if x["kind"] == "cold")
    warm = min(x["wall_s"] for x in runs if x["kind"] == "warm")
    met = cold <= TARGET_COLD_S
    print(
        f"first reset: cold {cold:.2f} s, warm {warm:.2f} s (best of {args.repeats}); "
        f"target cold <= {TARGET_COLD_S:.0f} s: {'met' if met else 'not met'}"
    )
    if args.json is not None:
        summary = {"runs": runs, "cold_s": cold, "warm_s": warm, "target_s": TARGET_COLD_S}
        args.json.write_text(json.dumps({**summary, "target_met": met}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
