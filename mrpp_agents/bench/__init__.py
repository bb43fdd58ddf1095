"""``mrpp bench``: the harness that regenerates the paper's Tables I–III and the speed
figures and runs the RL-gain and DAgger-gain experiments (:mod:`.harness`), its presets
(:mod:`.presets`; the experiments' settings :mod:`.experiments`), its typed cell records
(:mod:`.records`), a folder's results (:mod:`.results`), the report (:mod:`.report`),
the paired statistics (:mod:`.paired`, :mod:`.bootstrap`) and the speed benchmarks as
library code (:mod:`.speed`).

The names below are imported on first use, so that importing a submodule (e.g. the
records, which import without torch) stays light.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS: dict[str, str] = {
    "TABLES": "mrpp_agents.bench.harness",
    "plan": "mrpp_agents.bench.harness",
    "run_bench": "mrpp_agents.bench.harness",
    "ABLATION_VARIANTS": "mrpp_agents.bench.presets",
    "DaggerGain": "mrpp_agents.bench.experiments",
    "FinetuneGain": "mrpp_agents.bench.experiments",
    "PRESETS": "mrpp_agents.bench.presets",
    "Preset": "mrpp_agents.bench.presets",
    "BenchResults": "mrpp_agents.bench.results",
    "convert_results": "mrpp_agents.bench.results",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'mrpp_agents.bench' has no attribute {name!r}")
