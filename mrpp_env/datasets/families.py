"""The registered data sets: the paper's four, and a family where communication matters.

==================  ======  ==================================================================
name                stream  world
==================  ======  ==================================================================
``complex-grid``    0       the paper: complex map (angles U(0, 2 pi)), grid placement
``complex-random``  1       the paper: complex map, random placement
``simple-grid``     2       the paper: simple map (0, pi/2, pi), grid placement
``simple-random``   3       the paper: simple map, random placement
``walls-grid``      4       ours: 45 long walls (3/4/5 m) at complex angles, a compact team
                            on a 2 m lattice, robots that know their goal
                            (``goal_observation="exact"``)
``walls-random``    5       the same walls and goals, random placement (the contrast: a
                            spread-out team has little to tell itself)
==================  ======  ==================================================================

Every other parameter comes from the base config (the env defaults unless a caller such
as the benchmark harness gives one); a data set's own parameters override it. ``stream``
is the second entropy word of every world's generator
(:func:`mrpp_env.datasets.generate.world_rng`): fixed per name, so adding a data set
never changes another's worlds, and below ``mrpp_agents.evaluation.closed_loop.EVAL_STREAM`` (100), so
no data-set world is ever an evaluation world.

Why ``walls-*`` exists. On the paper's four data sets the information ceiling
(:mod:`mrpp_env.datasets.ceiling`) leaves communication almost nothing to add: the same
planner, knowing only the obstacles the robot's own lidar hits, already recovers 94-96 %
of the expert's labels, and adding the 1-hop neighbours' views gives 97-99 % with the
exact goal; with the goal as the paper's local map gives it (direction only beyond
``r_fov``) even the full map recovers only ~93 %. So no GNN can show the paper's +5 points
there. The family was chosen by measuring the ceiling with the goal as the policy
receives it ("observed"). Screening (1200 test labels, 20 worlds each, intervals about
+-2.5 points; complex angles, exact goals, 15 robots):

=====================================  ======  =======  =======
candidate                              own     +1-hop   +2-hop
=====================================  ======  =======  =======
40 x 3-5 m, grid 3 m                   0.821   0.897    0.929
40 x 3-5 m, grid 2.5 m                 0.827   0.898    0.925
40 x 3-5 m, grid 2 m                   0.820   0.918    0.936
40 x 3-5 m, grid 4 m                   0.810   0.853    0.882
30 x 4-6 m, grid 3 m                   0.864   0.919    0.949
40 x 3-5 m, random                     0.830   0.859    0.881
=====================================  ======  =======  =======

and, at 3000 labels (50 worlds), 40 walls on the 2 m grid gave own 0.846 / 1-hop 0.918
(+7.2 only), 45 walls 0.822 / 0.914 (+9.2), a 1.5 m grid +8.8, 20 robots +9.2, a 4 m
lidar +11.3 (not kept: it changes the paper's sensor). The registered data sets, measured
with ``python benchmarks/dataset_ceiling.py walls-grid --snapshots 1000 --labels 3000``
(the candidates: ``complex-grid --set ...``; seed 0, test split, 3000 labels from 50
worlds, observed goal, 95 % intervals over worlds; headroom paired over the same robots):

================  ====================  ====================  ===========================
data set          own view              +1-hop                headroom 1-hop (2-hop)
================  ====================  ====================  ===========================
``walls-grid``    0.820 [0.799, 0.841]  0.906 [0.887, 0.926]  +8.6 [+7.3, +10.0] (+10.0)
``walls-random``  0.847 [0.829, 0.863]  0.889 [0.873, 0.902]  +4.2 [+3.3, +5.2] (+5.3)
================  ====================  ====================  ===========================

Long walls occlude the robot's own view, and a compact team sees around them. Random
placement leaves ~2 neighbours per robot, so the headroom halves. 50 walls on a 3 m
grid, or 40 of 4-6 m, wall in goals and fail generation. The goal is exact because the
paper's clipped goal caps every ceiling, full map included: with the clipped goal these
walls give own 0.797 / 1-hop 0.827 / full map 0.822 — the team's views cannot help a
robot that does not know where its goal is. ``mrpp dataset-stats`` prints the ceiling of
any generated data set.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from mrpp_env.config import EnvConfig

__all__ = ["DATASETS", "FAMILY_DATASETS", "PAPER_DATASETS", "DatasetSpec", "dataset_config"]

_WALLS: tuple[tuple[str, Any], ...] = (
    ("map_type", "complex"),
    ("n_obstacles", 45),
    ("obstacle_lengths", (3.0, 4.0, 5.0)),
    ("goal_observation", "exact"),
)


@dataclass(frozen=True)
class DatasetSpec:
    """One registered data set.

    Attributes:
        name: the ``--dataset`` name.
        stream: the fixed entropy word of its worlds (unique, < 100).
        overrides: the :class:`~mrpp_env.EnvConfig` fields it fixes, as (name, value).
        description: one line for ``--help`` and reports.
    """

    name: str
    stream: int
    overrides: tuple[tuple[str, Any], ...]
    description: str

    def config(self, base: EnvConfig | None = None) -> EnvConfig:
        """``base`` (default ``EnvConfig()``) with this data set's parameters."""
        return (base or EnvConfig()).replace(**dict(self.overrides))

    @property
    def map_type(self) -> str:
        return str(dict(self.overrides)["map_type"])


def _paper(name: str, stream: int, map_type: str, placement: str) -> DatasetSpec:
    return DatasetSpec(
        name,
        stream,
        (("map_type", map_type), ("placement", placement)),
        f"the paper's {map_type} map, {placement} placement",
    )


DATASETS: dict[str, DatasetSpec] = {
    spec.name: spec
    for spec in (
        _paper("complex-grid", 0, "complex", "grid"),
        _paper("complex-random", 1, "complex", "random"),
        _paper("simple-grid", 2, "simple", "grid"),
        _paper("simple-random", 3, "simple", "random"),
        DatasetSpec(
            "walls-grid",
            4,
            (*_WALLS, ("placement", "grid"), ("grid_spacing", 2.0)),
            "40 long walls, a compact team on a 2 m lattice, exact goals (communication matters)",
        ),
        DatasetSpec(
            "walls-random",
            5,
            (*_WALLS, ("placement", "random")),
            "the walls of walls-grid, random placement (the contrast)",
        ),
    )
}
"""Every registered data set by name (the module table)."""

PAPER_DATASETS: tuple[str, ...] = ("simple-grid", "simple-random", "complex-grid", "complex-random")
FAMILY_DATASETS: tuple[str, ...] = ("walls-grid", "walls-random")


def dataset_config(name: str, base: EnvConfig | None = None) -> EnvConfig:
    """The env config of data set ``name`` (``base`` with its parameters)."""
    if name not in DATASETS:
        raise ValueError(f"dataset must be one of {sorted(DATASETS)}, got {name!r}")
    return DATASETS[name].config(base)
