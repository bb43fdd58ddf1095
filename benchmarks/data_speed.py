"""Data pipeline speed: expert data set generation, storage size, torch loading.

Command (a minute or two on 2 CPU cores)::

    python benchmarks/data_speed.py [--snapshots 2000] [--workers 2] [--out DIR]
                                    [--loader-dataset complex-grid] [--json OUT]

A thin wrapper of :func:`mrpp_agents.bench.speed.data.main` (what it measures and its
targets: :mod:`mrpp_agents.bench.speed.data`). A missed target is reported as "not met";
the exit status is 0 unless the run itself fails.
"""

import sys

from mrpp_agents.bench.speed.data import main

if __name__ == "__main__":
    sys.exit(main())
