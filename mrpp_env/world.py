"""World generation: obstacles per map type, starts and goals per placement.

:func:`generate_world` is pure: it reads the config, draws only from the
``np.random.Generator`` it is given, and returns an immutable :class:`WorldLayout`.

Obstacles
    ``n_obstacles`` rectangles with centre uniform in the arena ``[0, W]²`` (they may
    overlap each other and the walls), length uniform over ``obstacle_lengths``, width
    ``obstacle_width``; angle per map type — "simple": 0, pi/2 or pi with probabilities
    1/4, 1/2, 1/4 (the paper's (pi/2)·B(2, 0.5)), "complex": U(0, 2 pi).
Placement
    A position is *free* when its clearance to every obstacle and wall is at least
    ``robot_radius + placement_clearance`` and to every other start (resp. goal) centre
    at least ``2·robot_radius + placement_clearance``. "random": starts uniform over free
    positions (rejection sampling in batches). "grid": a lattice of spacing
    ``grid_spacing`` with a uniform random offset; the starts are the ``n_robots`` free
    lattice points nearest a uniformly drawn anchor, so the team starts in a compact
    formation where each robot has up to 8 lattice neighbours within r_COM = 5 m.
    Goals are always drawn as in "random", at least ``goal_tolerance`` (strictly) from
    the robot's own start so that no robot starts at its goal.
Reachability
    Every goal must be reachable from its start on the static map: the expert's
    distance field (:mod:`mrpp_env.planner`) must be finite there. A world that fails
    any step is redrawn, at most ``max_world_attempts`` times; then
    :class:`mrpp_env.WorldGenerationError` says which step failed most often. Before the
    first attempt, :func:`mrpp_env.limits.check_generation_feasible` refuses configs that no
    attempt can satisfy (too many obstacles or robots for the arena), naming the field.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass
from typing import NoReturn

import numpy as np

from mrpp_env.config import EnvConfig
from mrpp_env.errors import LayoutError, WorldGenerationError
from mrpp_env.geometry import clearance_to_static
from mrpp_env.limits import check_generation_feasible
from mrpp_env.planner import DistanceField, build_distance_field

_SIMPLE_ANGLES = np.array([0.0, np.pi / 2, np.pi])
_SIMPLE_PROBS = np.array([0.25, 0.5, 0.25])
_CANDIDATE_BATCH = 512
_MAX_BATCHES = 16


def _readonly(array: np.ndarray, shape_tail: tuple[int, ...], name: str) -> np.ndarray:
    out = np.array(array, dtype=np.float64, copy=True)
    if out.ndim != 1 + len(shape_tail) or out.shape[1:] != shape_tail:
        raise LayoutError(f"WorldLayout.{name} must have shape (n, {shape_tail}), got {out.shape}")
    if not np.all(np.isfinite(out)):
        raise LayoutError(f"WorldLayout.{name} must be finite, got {out!r}")
    out.flags.writeable = False
    return out


@dataclass(frozen=True, eq=False)
class WorldLayout:
    """One world: obstacles and each robot's start and goal (arena ``[0, W]²``, metres).

    Attributes:
        obstacles: (M, 5) float64 ``[cx, cy, length, width, angle_rad]``.
        starts: (N, 2) float64 start centres.
        goals: (N, 2) float64 goal positions.

    Arrays are copied and made read-only. Two layouts compare equal when all arrays are
    equal.
    """

    obstacles: np.ndarray
    starts: np.ndarray
    goals: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "obstacles", _readonly(self.obstacles, (5,), "obstacles"))
        object.__setattr__(self, "starts", _readonly(self.starts, (2,), "starts"))
        object.__setattr__(self, "goals", _readonly(self.goals, (2,), "goals"))
        if len(self.starts) != len(self.goals):
            raise LayoutError(
                f"WorldLayout.goals must have one row per start ({len(self.starts)}), "
                f"got {len(self.goals)}"
            )
        sizes = self.obstacles[:, 2:4]
        bad = np.flatnonzero(~(sizes > 0).all(axis=1))
        if len(bad):
            k = int(bad[0])
            raise LayoutError(
                f"WorldLayout.obstacles[{k}] must have length > 0 and width > 0, got "
                f"length {float(sizes[k, 0])!r}, width {float(sizes[k, 1])!r} ({len(bad)} obstacle(s) bad)"
            )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, WorldLayout):
            return NotImplemented
        return all(
            np.array_equal(getattr(self, k), getattr(other, k))
            for k in ("obstacles", "starts", "goals")
        )

    __hash__ = None  # type: ignore[assignment]

    def check_compatible(self, config: EnvConfig) -> None:
        """Raise :class:`LayoutError` if this layout's counts do not match ``config`` or
        a start or goal lies outside ``[robot_radius, W - robot_radius]²``."""
        if len(self.starts) != config.n_robots:
            raise LayoutError(
                f"layout has {len(self.starts)} robots but config.n_robots={config.n_robots}"
            )
        if len(self.obstacles) != config.n_obstacles:
            raise LayoutError(
                f"layout has {len(self.obstacles)} obstacles but "
                f"config.n_obstacles={config.n_obstacles}"
            )
        w = config.arena_size
        for name in ("starts", "goals"):
            pts = getattr(self, name)
            inside = (pts >= config.robot_radius) & (pts <= w - config.robot_radius)
            if not inside.all():
                k = int(np.flatnonzero(~inside.all(axis=1))[0])
                raise LayoutError(
                    f"layout.{name}[{k}] = {pts[k].tolist()} (robot {k}) lies outside the arena "
                    f"[{config.robot_radius}, {w - config.robot_radius}]²"
                )


def sample_obstacles(config: EnvConfig, rng: np.random.Generator) -> np.ndarray:
    """Draw the obstacles of one world: (n_obstacles, 5) float64 (see module docs)."""
    m = config.n_obstacles
    centres = rng.uniform(0.0, config.arena_size, size=(m, 2))
    lengths = rng.choice(np.asarray(config.obstacle_lengths, dtype=np.float64), size=m)
    if config.map_type == "simple":
        angles = rng.choice(_SIMPLE_ANGLES, size=m, p=_SIMPLE_PROBS)
    else:
        angles = rng.uniform(0.0, 2.0 * np.pi, size=m)
    widths = np.full(m, config.obstacle_width)
    return np.column_stack([centres, lengths, widths, angles])


def _free_mask(points: np.ndarray, obstacles: np.ndarray, config: EnvConfig) -> np.ndarray:
    need = config.robot_radius + config.placement_clearance
    return clearance_to_static(points, obstacles, config.arena_size) >= need


def _greedy_separated(
    candidates: np.ndarray,
    n: int,
    min_sep: float,
    avoid: np.ndarray | None = None,
    tolerance: float = 0.0,
) -> np.ndarray:
    """Take candidates in order, keeping those at least ``min_sep`` from all kept ones;
    with ``avoid``, slot ``i`` only takes a point farther than ``tolerance`` from
    ``avoid[i]``. Returns (<= n, 2)."""
    kept = np.empty((n, 2), dtype=np.float64)
    count = 0
    for c in np.asarray(candidates, dtype=np.float64).reshape(-1, 2):
        if avoid is not None and np.hypot(*(c - avoid[count])) <= tolerance:
            continue
        if count and np.hypot(c[0] - kept[:count, 0], c[1] - kept[:count, 1]).min() < min_sep:
            continue
        kept[count] = c
        count += 1
        if count == n:
            break
    return kept[:count].copy()


def sample_free_positions(
    obstacles: np.ndarray,
    config: EnvConfig,
    rng: np.random.Generator,
    avoid: np.ndarray | None = None,
) -> np.ndarray | None:
    """Uniform free positions for every robot, or ``None`` if they cannot be found.

    Args:
        obstacles: (M, 5) obstacle rows.
        config: the env config (``n_robots``, radius, clearance).
        rng: the generator to draw from.
        avoid: optional (N, 2) points; position ``i`` must lie farther than
            ``goal_tolerance`` from ``avoid[i]`` (a goal from its robot's start).

    Returns:
        (N, 2) float64 positions, or ``None`` after the batch budget is spent.
    """
    n = config.n_robots
    lo = config.robot_radius + config.placement_clearance
    hi = config.arena_size - lo
    min_sep = 2 * config.robot_radius + config.placement_clearance
    chosen = np.empty((0, 2))
    for _ in range(_MAX_BATCHES):
        cand = rng.uniform(lo, hi, size=(_CANDIDATE_BATCH, 2))
        cand = cand[_free_mask(cand, obstacles, config)]
        pool = cand if len(chosen) == 0 else np.concatenate([chosen, cand])
        chosen = _greedy_separated(pool, n, min_sep, avoid, config.goal_tolerance)
        if len(chosen) == n:
            return chosen
    return None


def sample_grid_positions(
    obstacles: np.ndarray, config: EnvConfig, rng: np.random.Generator
) -> np.ndarray | None:
    """Starts on a randomly offset lattice, the ``n_robots`` free points nearest a random
    anchor (a compact team). (N, 2) float64 sorted by distance to the anchor, or
    ``None`` when the lattice has too few free points."""
    s = config.grid_spacing
    lo = config.robot_radius + config.placement_clearance
    hi = config.arena_size - lo
    offset = rng.uniform(0.0, s, size=2)
    xs = np.arange(lo + offset[0], hi + 1e-12, s)
    ys = np.arange(lo + offset[1], hi + 1e-12, s)
    lattice = np.stack(np.meshgrid(xs, ys, indexing="xy"), axis=-1).reshape(-1, 2)
    lattice = lattice[_free_mask(lattice, obstacles, config)]
    anchor = rng.uniform(0.0, config.arena_size, size=2)
    if len(lattice) < config.n_robots:
        return None
    order = np.argsort(np.hypot(*(lattice - anchor).T), kind="stable")
    return lattice[order[: config.n_robots]]


def generate_world(config: EnvConfig, rng: np.random.Generator) -> WorldLayout:
    """Draw one world for ``config`` (see the module docstring for the distributions).

    Args:
        config: environment configuration.
        rng: the only source of randomness.

    Returns:
        A :class:`WorldLayout` whose every goal is reachable from its start.

    Raises:
        WorldGenerationError: when no valid world is found in
            ``config.max_world_attempts`` attempts (e.g. far too many obstacles).
    """
    return generate_world_with_field(config, rng)[0]


def _try_placement(
    config: EnvConfig,
    obstacles: np.ndarray,
    rng: np.random.Generator,
    failures: collections.Counter[str],
) -> tuple[WorldLayout, DistanceField] | None:
    """One attempt at starts and goals on ``obstacles``; ``None`` (and a counted
    failure reason) when placement or reachability fails."""
    if config.placement == "grid":
        starts = sample_grid_positions(obstacles, config, rng)
    else:
        starts = sample_free_positions(obstacles, config, rng)
    if starts is None:
        failures["placing the starts"] += 1
        return None
    goals = sample_free_positions(obstacles, config, rng, avoid=starts)
    if goals is None:
        failures["placing the goals"] += 1
        return None
    field = build_distance_field(config, obstacles, goals)
    if not np.all(np.isfinite(field.distance(starts, np.arange(config.n_robots)))):
        failures["goal reachability"] += 1
        return None
    return WorldLayout(obstacles=obstacles, starts=starts, goals=goals), field


def _give_up(config: EnvConfig, failures: collections.Counter[str], what: str) -> NoReturn:
    summary = ", ".join(f"{k}: {v}" for k, v in failures.most_common())
    raise WorldGenerationError(
        f"could not generate {what} for n_obstacles={config.n_obstacles}, "
        f"n_robots={config.n_robots}, placement={config.placement!r}, "
        f"arena_size={config.arena_size} in max_world_attempts={config.max_world_attempts} "
        f"attempts (failures — {summary})"
    )


def generate_world_with_field(
    config: EnvConfig, rng: np.random.Generator
) -> tuple[WorldLayout, DistanceField]:
    """Like :func:`generate_world`, also returning the expert's distance field of the
    world (built anyway for the reachability check; the env reuses it at reset)."""
    check_generation_feasible(config)
    failures: collections.Counter[str] = collections.Counter()
    for _ in range(config.max_world_attempts):
        placed = _try_placement(config, sample_obstacles(config, rng), rng, failures)
        if placed is not None:
            return placed
    _give_up(config, failures, "a world")


def generate_placement(
    config: EnvConfig, obstacles: np.ndarray, rng: np.random.Generator
) -> tuple[WorldLayout, DistanceField]:
    """New starts and goals (per ``config.placement``) on fixed ``obstacles``.

    Used to draw several team snapshots of one world. Raises
    :class:`WorldGenerationError` after ``config.max_world_attempts`` failed attempts.
    """
    obstacles = np.asarray(obstacles, dtype=np.float64).reshape(-1, 5)
    check_generation_feasible(config, obstacles)
    failures: collections.Counter[str] = collections.Counter()
    for _ in range(config.max_world_attempts):
        placed = _try_placement(config, obstacles, rng, failures)
        if placed is not None:
            return placed
    _give_up(config, failures, "a placement")
