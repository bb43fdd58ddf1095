"""Policy speed: training throughput, inference latency, parameters, message bytes.

Command::

    python benchmarks/policy_speed.py [--hops 2] [--device cpu|cuda] [--steps 5] [--json OUT]

A thin wrapper of :func:`mrpp_agents.bench.speed.policy.main` (what it measures:
:mod:`mrpp_agents.bench.speed.policy`).
"""

import sys

from mrpp_agents.bench.speed.policy import main

if __name__ == "__main__":
    sys.exit(main())
