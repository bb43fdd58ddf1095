"""``python -m mrpp_env.cli``."""

from mrpp_env.cli import main

raise SystemExit(main())
