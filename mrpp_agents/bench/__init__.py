"""``mrpp bench``: the harness that regenerates the paper's Tables I–III and the speed
figures (:mod:`.harness`), its presets (:mod:`.presets`) and report (:mod:`.report`)."""

from mrpp_agents.bench.harness import TABLES, plan, run_bench
from mrpp_agents.bench.presets import ABLATION_VARIANTS, PRESETS, Preset

__all__ = ["ABLATION_VARIANTS", "PRESETS", "TABLES", "Preset", "plan", "run_bench"]
