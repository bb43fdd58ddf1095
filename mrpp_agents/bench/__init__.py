"""``mrpp bench``: the harness that regenerates the paper's Tables I–III and the speed
figures (:mod:`.harness`), its presets (:mod:`.presets`), its typed cell records
(:mod:`.records`), a folder's results (:mod:`.results`), the report (:mod:`.report`)
and the speed benchmarks as library code (:mod:`.speed`).

The names below are imported on first use, so that importing a submodule (e.g. the
records, which :mod:`mrpp_agents.policies.pretrained` uses for its cell keys) stays light.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS: dict[str, str] = {
    "TABLES": "mrpp_agents.bench.harness",
    "plan": "mrpp_agents.bench.harness",
    "run_bench": "mrpp_agents.bench.harness",
    "ABLATION_VARIANTS": "mrpp_agents.bench.presets",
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
