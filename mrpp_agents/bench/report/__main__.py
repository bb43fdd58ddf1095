"""``python -m mrpp_agents.bench.report results.json [out_dir]``."""

from mrpp_agents.bench.report import main

raise SystemExit(main())
