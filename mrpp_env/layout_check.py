"""Is a given world layout physically possible? The checks of ``reset(options={"layout": …})``.

:func:`validate_layout` refuses, with a :class:`mrpp_env.LayoutError` (a ``ValueError``)
that names the robot or obstacle, a layout in which

* a robot's start overlaps an obstacle or a wall (the disc of radius ``robot_radius``
  around the start reaches into it), or two starts overlap each other;
* a robot's goal lies where the robot cannot stand (its disc would overlap an obstacle
  or a wall: a goal inside an obstacle, or in a gap narrower than the robot);
* a robot starts at its goal: ``|goal - start| <= goal_tolerance`` (it would count as
  reached before it moved; :func:`mrpp_env.generate_world` never draws such a pair);
* a goal is unreachable from its start on the static map (the expert's
  ``distance_to_goal`` is ``inf``, e.g. a walled-off goal).

Obstacle sizes (``length > 0``, ``width > 0``) and the arena bounds are checked by
:class:`mrpp_env.WorldLayout` and :meth:`mrpp_env.WorldLayout.check_compatible`, always.

Choices
    *Overlap tolerance.* An overlap counts only beyond :data:`CONTACT_TOLERANCE` (1 cm),
    the physics' own penetration bound (:mod:`mrpp_env.physics`): every state the env
    itself produces, contacts included, is accepted as a start, while a start 15 cm
    deep or two starts 0.1 m apart are not. :func:`mrpp_env.generate_world` keeps
    ``robot_radius + placement_clearance`` from obstacles and walls and
    ``2·robot_radius + placement_clearance`` between starts, so every layout it draws
    passes with room to spare (a property test checks many seeds).
    *Not checked.* Goals closer than ``2·robot_radius`` to each other or to another
    robot's start: a robot is done within ``goal_tolerance`` of its goal, so such goals
    can still all be reached (the generator keeps them apart anyway).
    *Opt-out.* ``reset(options={"layout": layout, "validate_layout": False})`` skips
    these checks, for users who deliberately test such states.
"""

from __future__ import annotations

import reprlib
import warnings
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from mrpp_env.config import EnvConfig
from mrpp_env.errors import LayoutError
from mrpp_env.geometry import point_rectangle_distance
from mrpp_env.planner import DistanceField, build_distance_field
from mrpp_env.world import WorldLayout, generate_world_with_field

CONTACT_TOLERANCE: float = 0.01
"""Metres of overlap tolerated between a robot disc and an obstacle, a wall or another
start (the physics' penetration bound)."""

_OPT_OUT = "(pass reset(options={'layout': layout, 'validate_layout': False}) to run it anyway)"


def _refuse(message: str) -> LayoutError:
    return LayoutError(f"layout refused: {message} {_OPT_OUT}")


def _nearest_static(
    points: np.ndarray, obstacles: np.ndarray, arena_size: float
) -> tuple[np.ndarray, np.ndarray]:
    """(K,) clearance of each point to the nearest obstacle or wall (negative inside) and
    (K,) index of that obstacle, ``-1`` for a wall."""
    walls = np.minimum(points, arena_size - points).min(axis=1)
    if len(obstacles) == 0:
        return walls, np.full(len(points), -1)
    to_obstacles = point_rectangle_distance(points, obstacles)  # (K, M)
    nearest = to_obstacles.argmin(axis=1)
    obstacle_clearance = to_obstacles[np.arange(len(points)), nearest]
    wall_closer = walls < obstacle_clearance
    return np.where(wall_closer, walls, obstacle_clearance), np.where(wall_closer, -1, nearest)


def _check_clearance(
    points: np.ndarray, what: str, obstacles: np.ndarray, config: EnvConfig
) -> None:
    clearance, nearest = _nearest_static(points, obstacles, config.arena_size)
    overlap = config.robot_radius - clearance
    bad = np.flatnonzero(overlap > CONTACT_TOLERANCE)
    if not len(bad):
        return
    i = int(bad[0])
    where = "a wall" if nearest[i] < 0 else f"obstacle {int(nearest[i])}"
    if nearest[i] >= 0 and clearance[i] < 0:
        depth = f"lies {-clearance[i]:.3g} m deep inside {where}"
    else:
        depth = (
            f"is {clearance[i]:.3g} m from {where}, so the robot's disc "
            f"(robot_radius={config.robot_radius}) overlaps it by {overlap[i]:.3g} m"
        )
    raise _refuse(
        f"robot {i}'s {what} {points[i].tolist()} {depth} (tolerance {CONTACT_TOLERANCE} m);"
        f" {len(bad)} robot(s) affected."
    )


def _check_start_separation(starts: np.ndarray, config: EnvConfig) -> None:
    n = len(starts)
    if n < 2:
        return
    gap = np.hypot(*(starts[:, None, :] - starts[None, :, :]).transpose(2, 0, 1))
    gap[np.arange(n), np.arange(n)] = np.inf
    need = 2.0 * config.robot_radius - CONTACT_TOLERANCE
    i, j = np.unravel_index(int(np.argmin(gap)), gap.shape)
    if gap[i, j] < need:
        i, j = sorted((int(i), int(j)))
        raise _refuse(
            f"robots {i} and {j} start {gap[i, j]:.3g} m apart (centres {starts[i].tolist()} "
            f"and {starts[j].tolist()}), closer than 2·robot_radius = "
            f"{2 * config.robot_radius} m: their discs overlap."
        )


def validate_layout(
    layout: WorldLayout, config: EnvConfig, field: DistanceField | None = None
) -> None:
    """Raise :class:`mrpp_env.LayoutError` unless ``layout`` is physically possible.

    See the module docstring for the checks and the tolerance.

    Args:
        layout: the world; it must already satisfy
            :meth:`mrpp_env.WorldLayout.check_compatible` for ``config``.
        config: uses ``robot_radius``, ``arena_size``, ``goal_tolerance`` and the
            planner fields (reachability).
        field: the layout's distance field if already built (the env builds it anyway);
            built here otherwise.
    """
    starts, goals, obstacles = layout.starts, layout.goals, layout.obstacles
    _check_clearance(starts, "start", obstacles, config)
    _check_start_separation(starts, config)
    _check_clearance(goals, "goal", obstacles, config)
    to_goal = np.hypot(*(goals - starts).T)
    at_goal = np.flatnonzero(to_goal <= config.goal_tolerance)
    if len(at_goal):
        i = int(at_goal[0])
        raise _refuse(
            f"robot {i} starts at its goal: |goal - start| = {to_goal[i]:.3g} m <= "
            f"goal_tolerance = {config.goal_tolerance} m (start {starts[i].tolist()}, goal "
            f"{goals[i].tolist()}); it would count as reached before moving."
        )
    if field is None:
        field = build_distance_field(config, obstacles, goals)
    distance = field.distance(starts, np.arange(len(starts)))
    unreachable = np.flatnonzero(~np.isfinite(distance))
    if len(unreachable):
        i = int(unreachable[0])
        raise _refuse(
            f"robot {i}'s goal {goals[i].tolist()} is unreachable from its start "
            f"{starts[i].tolist()} on the static map (distance_to_goal = inf with obstacles "
            f"inflated by robot_radius + planner_margin = "
            f"{config.robot_radius + config.planner_margin} m); {len(unreachable)} robot(s) "
            "affected."
        )


RESET_OPTIONS: tuple[str, ...] = ("layout", "validate_layout")
"""Keys that ``reset(options=...)`` understands (others are ignored with a warning)."""


def check_reset_options(options: Any) -> dict[str, Any]:
    """``reset(options=...)`` as a dict: ``None`` → ``{}``; anything but a mapping is a
    ``ValueError`` naming its type and value; an unknown key is warned about (at the
    caller of ``reset``) and ignored — PettingZoo's own checker passes extra keys."""
    if options is not None and not isinstance(options, Mapping):
        raise ValueError(
            "reset(options=...) must be a dict (or None), got "
            f"{type(options).__name__} {reprlib.repr(options)}"
        )
    options = dict(options or {})
    unknown = sorted(set(options) - set(RESET_OPTIONS))
    if unknown:
        warnings.warn(
            f"reset options has unknown key(s) {unknown}, ignored; known: {list(RESET_OPTIONS)}",
            stacklevel=3,
        )
    return options


def world_from_options(
    config: EnvConfig, options: Mapping[str, Any], rng: Callable[[], np.random.Generator]
) -> tuple[WorldLayout, DistanceField]:
    """The world of a reset and its distance field: ``options["layout"]`` (checked with
    :func:`validate_layout` unless ``options["validate_layout"]`` is False; sizes and
    bounds always), or a new world drawn from ``rng()``."""
    layout = options.get("layout")
    if layout is None:
        return generate_world_with_field(config, rng())
    if not isinstance(layout, WorldLayout):
        raise ValueError(f"options['layout'] must be a WorldLayout, got {layout!r}")
    check = options.get("validate_layout", True)
    if not isinstance(check, bool):
        raise ValueError(f"options['validate_layout'] must be a bool, got {check!r}")
    layout.check_compatible(config)
    field = build_distance_field(config, layout.obstacles, layout.goals)
    if check:
        validate_layout(layout, config, field)
    return layout, field
