"""The registered data sets: the paper's four, and a family where communication matters.

==================  ======  ==================================================================
name                stream  world
==================  ======  ==================================================================
``complex-grid``    0       the paper: complex map (angles U(0, 2 pi)), grid placement
``complex-random``  1       the paper: complex map, random placement
``simple-grid``     2       the paper: simple map (0, pi/2, pi), grid placement
``simple-random``   3       the paper: simple map, random placement
``walls-grid``      4       ours: 40 long walls (3/4/5 m) at complex angles, a compact team
                            on a 2 m lattice, robots that know their goal
                            (``goal_observation="exact"``)
``walls-random``    5       the same walls and goals, random placement (the contrast: a
                            spread-out team has little to tell itself)
==================  ======  ==================================================================

Every other parameter comes from the base config (the env defaults unless a caller such
as the benchmark harness gives one); a data set's own parameters override it. ``stream``
is the second entropy word of every world's generator
(:func:`mrpp_env.datasets.generate.world_rng`): fixed per name, so adding a data set
never changes another's worlds, and below ``mrpp_agents.evaluate.EVAL_STREAM`` (100), so
no data-set world is ever an evaluation world.

Why ``walls-*`` exists. On the paper's four data sets the information ceiling
(:mod:`mrpp_env.datasets.ceiling`) leaves communication almost nothing to add: the same
planner, knowing only the obstacles the robot's own lidar hits, already recovers 94-96 %
of the expert's labels, and adding the 1-hop neighbours' views gives 97-99 % with the
exact goal; with the goal as the paper's local map gives it (direction only beyond
``r_fov``) even the full map recovers only ~93 %. So no GNN can show the paper's +5 points
there. ``walls-grid`` was chosen by measuring the ceiling (1200 test labels per candidate,
20 worlds, 95 % intervals about +-2.5 points; goal as the policy receives it):

=====================================  ======  =======  =======
candidate (complex, exact goal)        own     +1-hop   +2-hop
=====================================  ======  =======  =======
40 x 3-5 m, grid 3 m                   0.821   0.897    0.929
40 x 3-5 m, grid 2.5 m                 0.827   0.898    0.925
**40 x 3-5 m, grid 2 m (walls-grid)**  0.820   0.918    0.936
40 x 3-5 m, grid 4 m                   0.810   0.853    0.882
35 x 3-5 m, grid 3 m                   0.823   0.893    0.921
30 x 4-6 m, grid 3 m                   0.864   0.919    0.949
40 x 3-5 m, random (walls-random)      0.830   0.859    0.881
=====================================  ======  =======  =======

Long walls occlude the robot's own view (own-view ceiling ~0.82, against 0.94-0.96), and a
compact team sees around them (+10 points with one hop). Random placement leaves ~2
neighbours per robot, and the headroom falls to ~3 points. 50 walls of 3-5 m, or 40 of
4-6 m, already wall in goals and fail generation. The goal is exact because the clipped
goal of the paper caps every ceiling, full map included (measured 0.88 there), whatever
the team shares. ``mrpp dataset-stats`` prints the ceiling of any generated data set
(``walls-grid``'s at >= 1000 labels is in the README).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from mrpp_env.config import EnvConfig

__all__ = ["DATASETS", "FAMILY_DATASETS", "PAPER_DATASETS", "DatasetSpec", "dataset_config"]

_WALLS: tuple[tuple[str, Any], ...] = (
    ("map_type", "complex"),
    ("n_obstacles", 40),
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
