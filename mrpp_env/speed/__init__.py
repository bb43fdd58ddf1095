"""Speed measurements as library code, without torch.

* :mod:`.report` — the types every speed benchmark reports with (this package's env
  benchmark and the ``mrpp_agents.bench.speed`` data / policy / VMAS benchmarks): a
  :class:`Figure` is one headline number (what was measured, the quantity, the value, an
  optional :class:`Target`); a :class:`SpeedReport` is a benchmark's figures plus
  ``details``, every measured number (seeds, counts, configs, versions) as JSON text. A
  missed target is a measurement, reported as "not met": no benchmark exits non-zero
  for it.
* :mod:`.env` — the env benchmark (``python -m mrpp_env.speed``): settings, targets,
  figures, command line; its timers are :mod:`.timing`'s.
"""

from mrpp_env.speed.env import (
    THREAD_VARIABLES,
    EnvSpeedSettings,
    env_figures,
    env_parser,
    env_report,
    measure_env,
    pin_to_one_core,
    run_env_cli,
    settings_from_args,
)
from mrpp_env.speed.report import Figure, SpeedReport, Target, dumps_details, format_value

__all__ = [
    "THREAD_VARIABLES",
    "EnvSpeedSettings",
    "Figure",
    "SpeedReport",
    "Target",
    "dumps_details",
    "env_figures",
    "env_parser",
    "env_report",
    "format_value",
    "measure_env",
    "pin_to_one_core",
    "run_env_cli",
    "settings_from_args",
]
