"""The paper protocol's fixed names: the Table III variants, the closed-loop columns and
the data sets whose configs draw their worlds, and the paper's budget. A leaf module
without torch, so the cell records can import it at their top (:mod:`.presets`
re-exports every name)."""

from __future__ import annotations

from types import MappingProxyType

ABLATION_VARIANTS: MappingProxyType[str, MappingProxyType[str, str]] = MappingProxyType(
    {
        "none": MappingProxyType({"edge_basis": "none"}),
        "rbf": MappingProxyType({"edge_basis": "rbf"}),
        "bbf-sbf": MappingProxyType({"edge_basis": "bbf-sbf"}),
        "fourier": MappingProxyType({"edge_basis": "bbf-sbf", "angular_basis": "fourier"}),
    }
)
"""Table III variants → GeoGNN options ("fourier" is ours, not in the paper); read-only."""

MAP_TYPES: tuple[str, ...] = ("simple", "complex", "walls")
"""Closed-loop columns (Table II): the label of a kind of evaluation world."""
PAPER_MAP_TYPES: tuple[str, ...] = ("simple", "complex")
"""The paper's Table II columns (``walls`` is the family added where communication
matters, :mod:`mrpp_env.datasets.families`)."""
EVAL_WORLDS: MappingProxyType[str, str] = MappingProxyType(
    {"simple": "simple-random", "complex": "complex-random", "walls": "walls-grid"}
)
"""Closed-loop column → the data set whose config draws its evaluation worlds (on the
evaluation stream, never a data-set world) and whose models it evaluates."""
PAPER_STEPS = 100 * 1000
"""The paper's optimizer steps per training run (100 epochs × 1000 iterations)."""
PAPER_MAPS = 500
"""The paper's evaluation maps per map type."""

TABLES: tuple[str, ...] = ("table1", "table2", "table3", "speed", "finetune")
"""What a preset runs and ``only`` / ``--only`` may name: the paper's tables, the speed
benchmarks and the fine-tuning experiment (:mod:`mrpp_agents.bench.records.finetune`)."""
PAPER_TABLES: tuple[str, ...] = ("table1", "table2", "table3", "speed")
"""The tables of a preset that does not say (every built-in paper preset)."""

__all__ = [
    "ABLATION_VARIANTS",
    "EVAL_WORLDS",
    "MAP_TYPES",
    "PAPER_MAPS",
    "PAPER_MAP_TYPES",
    "PAPER_STEPS",
    "PAPER_TABLES",
    "TABLES",
]
