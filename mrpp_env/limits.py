"""Up-front limits: refuse configs that would exhaust memory or that world generation
cannot satisfy, in milliseconds, with a ``ValueError`` naming the field.

Two checks, both estimates from the counts alone (nothing is allocated or drawn):

:func:`check_memory` (called by :class:`mrpp_env.EnvConfig`)
    Adds up the largest arrays an env of the config allocates (:func:`memory_estimate`:
    observation spaces and one step's observations, the lidar, the communication graph,
    the expert's planner, the start lattice of grid placement) and refuses a config
    whose estimate exceeds :data:`MEMORY_LIMIT_BYTES`, naming the field whose term is
    the largest. The terms are upper-bound estimates within a small factor of what numpy
    really allocates; they exist to turn a MemoryError after seconds (or a swapping
    machine) into an immediate, named error.

:func:`check_generation_feasible` (called by :func:`mrpp_env.generate_world` and
:func:`mrpp_env.world.generate_placement` before the first attempt)
    Obstacle centres are uniform, so the fraction of the arena that no obstacle inflated
    by ``rho`` covers is, for a Boolean model, ``phi(rho) = exp(-n_obstacles · A(rho) /
    W²)`` with ``A(rho)`` the mean area of an obstacle inflated by ``rho`` (a rounded
    rectangle). Two conditions follow:

    * *Reachability* (``n_obstacles``): with ``rho = robot_radius + planner_margin`` the
      free fraction must be at least :data:`MIN_FREE_FRACTION` (0.3). Measured with
      the defaults (20 m, 15 robots, 12 attempts each): 100 obstacles (phi = 0.49) give a
      world on 25 % of attempts, 150 obstacles (phi = 0.34) on none — below that, free
      space falls apart into pockets and some goal is always walled off. The limit is
      about 170 obstacles in the default 20 m arena, 2700 in an 80 m one.
    * *Packing* (``n_robots``): starts (and goals) are drawn by greedy rejection
      sampling with a fixed candidate budget; the discs of diameter ``2·robot_radius +
      placement_clearance`` of the team may cover at most :data:`MAX_PACKING` (0.3) of
      the free area (with ``rho = robot_radius + placement_clearance``), well below the
      0.547 jamming limit of random sequential adsorption, where the sampler stalls.
      That is about 590 robots in the default 20 m arena (400 take ~1 s to place).
      Grid placement needs at least ``n_robots`` free lattice points (expected count).

    A refused config raises :class:`mrpp_env.WorldGenerationError` (a ``ValueError``)
    naming the field, in well under a second, instead of spending
    ``max_world_attempts`` attempts (``n_obstacles=2000`` took ~200 s,
    ``n_robots=1000`` ~49 min). Explicit layouts (``reset(options={"layout": …})``) are
    not subject to it: a dense hand-made maze is fine.

The limits are module constants; a user with a bigger machine may raise
:data:`MEMORY_LIMIT_BYTES` before building configs.

The checks take any object with the fields of :class:`ConfigFields` (an
:class:`mrpp_env.EnvConfig` in practice) rather than importing ``EnvConfig``:
``EnvConfig.__post_init__`` calls :func:`check_memory`, so this module sits below
:mod:`mrpp_env.config` in the import graph.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from mrpp_env.errors import WorldGenerationError

MEMORY_LIMIT_BYTES: int = 8 * 2**30
"""Largest estimated working set of one env (8 GiB: a third of this project's 24 GiB
machine class, so that a test run, a data-set worker and the env fit side by side)."""

MIN_FREE_FRACTION: float = 0.3
"""Smallest expected fraction of the arena left free by obstacles inflated by
``robot_radius + planner_margin`` (see the module docstring)."""

MAX_PACKING: float = 0.3
"""Largest fraction of the expected free area the team's discs may cover."""

_OBSTACLE_ROWS_BYTES = 48  # (K, M) float64 temporaries of point_rectangle_distance


class ConfigFields(Protocol):
    """The :class:`mrpp_env.EnvConfig` fields the estimates read (metres, counts; the
    meanings are ``EnvConfig``'s)."""

    @property
    def arena_size(self) -> float: ...
    @property
    def n_obstacles(self) -> int: ...
    @property
    def obstacle_lengths(self) -> tuple[float, ...]: ...
    @property
    def obstacle_width(self) -> float: ...
    @property
    def n_robots(self) -> int: ...
    @property
    def robot_radius(self) -> float: ...
    @property
    def placement(self) -> str: ...
    @property
    def placement_clearance(self) -> float: ...
    @property
    def grid_spacing(self) -> float: ...
    @property
    def local_map_size(self) -> int: ...
    @property
    def map_channels(self) -> int: ...
    @property
    def memory_scale(self) -> int: ...
    @property
    def memory_grid_size(self) -> int: ...
    @property
    def lidar_rays(self) -> int: ...
    @property
    def planner(self) -> str: ...
    @property
    def planner_margin(self) -> float: ...
    @property
    def grid_resolution(self) -> float: ...


def _inflated_area(config: ConfigFields, rho: float) -> float:
    """Mean area (m²) of an obstacle inflated by ``rho``: a rounded rectangle."""
    lengths = config.obstacle_lengths
    w = config.obstacle_width
    mean = sum((length + 2 * rho) * (w + 2 * rho) for length in lengths) / len(lengths)
    return mean - (4 - math.pi) * rho * rho


def free_fraction(config: ConfigFields, rho: float, obstacles: np.ndarray | None = None) -> float:
    """Expected fraction of the arena outside every obstacle inflated by ``rho``: of
    ``config.n_obstacles`` random obstacles, or of the given (M, 5) ``obstacles`` (their
    inflated areas, placed as if at random)."""
    if obstacles is None:
        covered = config.n_obstacles * _inflated_area(config, rho)
    else:
        sizes = np.asarray(obstacles, dtype=np.float64).reshape(-1, 5)[:, 2:4]
        covered = float(((sizes[:, 0] + 2 * rho) * (sizes[:, 1] + 2 * rho)).sum())
        covered -= len(sizes) * (4 - math.pi) * rho * rho
    return math.exp(-covered / config.arena_size**2)


def _lattice_points(config: ConfigFields) -> float:
    lo = config.robot_radius + config.placement_clearance
    side = max(config.arena_size - 2 * lo, 0.0)
    return (math.floor(side / config.grid_spacing) + 1.0) ** 2


def memory_estimate(config: ConfigFields) -> dict[str, tuple[float, str]]:
    """Estimated peak bytes of one env, per responsible field.

    Returns:
        ``{field: (bytes, what)}`` for ``local_map_size``, ``lidar_rays``, ``n_robots``,
        ``n_obstacles`` (visibility planner) or ``grid_resolution`` (grid planner), with
        the obstacle memory ``memory_scale`` (``N·G²`` bools, the env's and a copy per
        stored state) and, for grid placement, ``arena_size`` (the start lattice).
    """
    n = float(config.n_robots)
    d = float(config.local_map_size)
    c = float(config.map_channels)
    rays = float(config.lidar_rays)
    m = float(config.n_obstacles)
    # Observation spaces (one per agent, low and high), the team env's stacked space, one
    # step's observations and the team env's copies: float32 unless noted.
    out = {
        "local_map_size": (
            28.0 * c * n * d * d,
            f"{config.map_channels}·d² float32 local-map cells per robot",
        ),
        "lidar_rays": (36.0 * n * rays + 32.0 * rays, "lidar ranges and ray tables"),
        "n_robots": (170.0 * n * n, "N × N neighbour arrays (observations, graph)"),
    }
    if config.planner == "visibility":
        v = 8.0 * m
        out["n_obstacles"] = (8.0 * v * v + 72.0 * n * v, "visibility graph, 8 vertices/obstacle")
    else:
        cells = (config.arena_size / config.grid_resolution) ** 2
        out["grid_resolution"] = (cells * (8.0 * n + 25.0), "grid planner fields (one per goal)")
    if config.memory_scale:
        g = float(config.memory_grid_size)
        out["memory_scale"] = (
            4.0 * n * g * g,
            f"obstacle memory, {config.memory_grid_size}² cells per robot",
        )
    if config.placement == "grid":
        k = _lattice_points(config)
        out["arena_size"] = (
            k * (64.0 + _OBSTACLE_ROWS_BYTES * m),
            f"start lattice of (arena_size / grid_spacing)² ≈ {k:.3g} points",
        )
    return out


def check_memory(config: ConfigFields) -> None:
    """Raise ``ValueError`` naming the largest term's field when the estimate of
    :func:`memory_estimate` exceeds :data:`MEMORY_LIMIT_BYTES`."""
    terms = memory_estimate(config)
    total = sum(b for b, _ in terms.values())
    if total <= MEMORY_LIMIT_BYTES:
        return
    name, (size, what) = max(terms.items(), key=lambda kv: kv[1][0])
    raise ValueError(
        f"EnvConfig.{name}={getattr(config, name)!r} is too large: an env would need about "
        f"{total / 2**30:.3g} GiB, {size / 2**30:.3g} GiB of it for {what}, more than "
        f"the {MEMORY_LIMIT_BYTES / 2**30:.3g} GiB limit (mrpp_env.limits.MEMORY_LIMIT_BYTES)"
    )


def check_generation_feasible(config: ConfigFields, obstacles: np.ndarray | None = None) -> None:
    """Raise :class:`mrpp_env.WorldGenerationError` naming the field when world
    generation cannot succeed (see the module docstring).

    Args:
        config: the env config.
        obstacles: (M, 5) fixed obstacles (:func:`mrpp_env.world.generate_placement`):
            the reachability estimate is skipped (the map is given) and the packing uses
            their areas.
    """
    if config.n_obstacles and obstacles is None:
        rho = config.robot_radius + config.planner_margin
        phi = free_fraction(config, rho)
        if phi < MIN_FREE_FRACTION:
            area = _inflated_area(config, rho)
            most = math.floor(math.log(1 / MIN_FREE_FRACTION) * config.arena_size**2 / area)
            raise WorldGenerationError(
                f"EnvConfig.n_obstacles={config.n_obstacles} is too many for "
                f"arena_size={config.arena_size}: obstacles inflated by robot_radius + "
                f"planner_margin = {rho:.3g} m leave an expected {100 * phi:.2g} % of the arena "
                f"free (< {100 * MIN_FREE_FRACTION:.0f} %), so goals are walled off; use at "
                f"most {most} obstacles here or a larger arena_size"
            )
    rho = config.robot_radius + config.placement_clearance
    box = max(config.arena_size - 2 * rho, 0.0) ** 2
    free_area = box * free_fraction(config, rho, obstacles)
    disc = math.pi * (config.robot_radius + config.placement_clearance / 2) ** 2
    packing = config.n_robots * disc / max(free_area, 1e-300)
    if packing > MAX_PACKING:
        most = math.floor(MAX_PACKING * free_area / disc)
        raise WorldGenerationError(
            f"EnvConfig.n_robots={config.n_robots} robots do not fit: their discs (diameter "
            f"2·robot_radius + placement_clearance) would cover {100 * packing:.3g} % of the "
            f"expected {free_area:.4g} m² of free space (at most {100 * MAX_PACKING:.0f} % can "
            f"be placed by random sampling); use at most {most} robots here, fewer "
            "obstacles or a larger arena_size"
        )
    if config.placement == "grid":
        lattice = _lattice_points(config) * free_fraction(config, rho, obstacles)
        if lattice < config.n_robots:
            raise WorldGenerationError(
                f"EnvConfig.n_robots={config.n_robots} exceeds the expected {lattice:.3g} free "
                f"points of the grid_spacing={config.grid_spacing} start lattice "
                f"(arena_size={config.arena_size}); use fewer robots, a smaller grid_spacing "
                "or placement='random'"
            )
