"""``python -m mrpp_agents.bench.speed {env,data,policy} [options]``."""

import sys

from mrpp_agents.bench.speed import main

sys.exit(main())
