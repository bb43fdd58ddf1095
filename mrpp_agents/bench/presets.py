"""Presets of the benchmark harness: how much of the paper's protocol to run.

=========  ==================================================================================
preset     what it runs
=========  ==================================================================================
``smoke``  seconds-to-minutes sanity run (CI): one data set of 40 snapshots with 5-robot
           teams, cnn + geognn at 1 hop, 2 training iterations, 2 evaluation maps
``quick``  a meaningful subset in about an hour on a 2-core CPU: the 4 data sets (1000
           snapshots each), all 5 models at 2 hops, 3 × 50 iterations, Table II on 50
           maps per map type, the Table III ablation on ``simple-random``
``paper``  the full protocol (a GPU or a cluster): 10 000 snapshots per data set, hops 1–3,
           best of 5 seeds, 100 × 1000 iterations, 500 maps per map type
=========  ==================================================================================

Table II evaluates the models trained on ``{map_type}-random`` at ``table2_hops`` (the
best seed by validation accuracy), inside the paper's safe sequential execution, next to
the expert. Table III trains GeoGNN at ``ablation_hops`` with each ``edge_basis`` (and our
``angular_basis="fourier"``) on ``ablation_dataset``, and evaluates each variant (best
seed) the same way on ``eval_maps`` maps of that data set's map type (its FT/SR columns).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from mrpp_agents.nn import NETWORKS
from mrpp_env.datasets import DATASETS, PAPER_DATASETS

ABLATION_VARIANTS: dict[str, dict[str, str]] = {
    "none": {"edge_basis": "none"},
    "rbf": {"edge_basis": "rbf"},
    "bbf-sbf": {"edge_basis": "bbf-sbf"},
    "fourier": {"edge_basis": "bbf-sbf", "angular_basis": "fourier"},
}
"""Table III variants → GeoGNN options ("fourier" is ours, not in the paper)."""


@dataclass(frozen=True)
class Preset:
    """Everything a harness run does (see the module table)."""

    name: str
    datasets: tuple[str, ...]
    snapshots: int
    models: tuple[str, ...]
    hops: tuple[int, ...]
    seeds: tuple[int, ...]
    epochs: int
    iterations: int
    batch_size: int
    eval_maps: int
    eval_map_types: tuple[str, ...]
    table2_hops: int
    ablation_dataset: str
    ablation_hops: int
    ablation_variants: tuple[str, ...]
    n_robots: int = 15
    n_obstacles: int = 30
    speed_args: dict[str, tuple[str, ...]] = field(default_factory=dict)
    """Extra command-line arguments of each speed benchmark script (by cell name)."""

    def __post_init__(self) -> None:
        unknown = sorted(set(self.datasets) - set(DATASETS))
        if unknown or self.ablation_dataset not in self.datasets:
            raise ValueError(
                f"Preset {self.name}: unknown data sets {unknown or self.ablation_dataset}"
            )
        if sorted(set(self.models) - set(NETWORKS)):
            raise ValueError(f"Preset {self.name}: unknown models {self.models}")


PRESETS: dict[str, Preset] = {
    "smoke": Preset(
        name="smoke",
        datasets=("simple-random",),
        snapshots=40,
        models=("cnn", "geognn"),
        hops=(1,),
        seeds=(0,),
        epochs=1,
        iterations=2,
        batch_size=4,
        eval_maps=2,
        eval_map_types=("simple",),
        table2_hops=1,
        ablation_dataset="simple-random",
        ablation_hops=1,
        ablation_variants=("none", "fourier"),
        n_robots=5,
        n_obstacles=10,
        speed_args={
            "env": (
                "--steps",
                "100",
                "--skip-vmas",
                "--lidar-calls",
                "100",
                "--expert-worlds",
                "2",
            ),
            "data": ("--snapshots", "100"),
            "policy": ("--steps", "1"),
        },
    ),
    "quick": Preset(
        name="quick",
        datasets=tuple(sorted(PAPER_DATASETS)),
        snapshots=1000,
        models=NETWORKS,
        hops=(2,),
        seeds=(0,),
        epochs=3,
        iterations=50,
        batch_size=16,
        eval_maps=50,
        eval_map_types=("simple", "complex"),
        table2_hops=2,
        ablation_dataset="simple-random",
        ablation_hops=2,
        ablation_variants=tuple(ABLATION_VARIANTS),
        speed_args={"env": ("--steps", "1000")},
    ),
    "paper": Preset(
        name="paper",
        datasets=tuple(sorted(PAPER_DATASETS)),
        snapshots=10_000,
        models=NETWORKS,
        hops=(1, 2, 3),
        seeds=(0, 1, 2, 3, 4),
        epochs=100,
        iterations=1000,
        batch_size=16,
        eval_maps=500,
        eval_map_types=("simple", "complex"),
        table2_hops=2,
        ablation_dataset="simple-random",
        ablation_hops=2,
        ablation_variants=tuple(ABLATION_VARIANTS),
    ),
}
