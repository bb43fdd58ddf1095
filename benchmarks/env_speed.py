"""Single-core speed of the mrpp env, its lidar and its expert, and of the same scene in VMAS.

Command (about a minute on a 2-core machine, half of it VMAS)::

    python benchmarks/env_speed.py [--steps 2000] [--seed 0] [--json OUT.json] [--skip-vmas]
        [--scale-steps 200] [--no-scaling]

(with the scaling sizes of :data:`mrpp_agents.bench.speed.env_measure.SCALES` unless ``--no-scaling``; the
240-robot world's resets alone take seconds).

A thin wrapper: it sets ``NUMBA_NUM_THREADS``, ``OMP_NUM_THREADS`` and ``MKL_NUM_THREADS``
to 1 before numba / torch load and runs :func:`mrpp_agents.bench.speed.env.main` (what
each figure means and the targets: :mod:`mrpp_agents.bench.speed.env_measure`). A missed target is reported
as "not met"; the exit status is 0 unless the run itself fails.
"""

import os
import sys

for _name in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_name] = "1"  # before numba / torch are imported

from mrpp_agents.bench.speed.env import main  # noqa: E402

if __name__ == "__main__":
    args = sys.argv[1:]
    if "--no-scaling" in args:
        args.remove("--no-scaling")
    elif "--scaling" not in args:
        args.append("--scaling")
    sys.exit(main(args))
