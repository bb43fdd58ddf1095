"""``python -m mrpp_env.speed``: the env benchmark without VMAS (no torch)."""

import sys

from mrpp_env.speed.env import main

sys.exit(main(prog="python -m mrpp_env.speed"))
