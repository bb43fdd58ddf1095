"""Frozen, validated configuration of the MRPP environment.

Every parameter of the paper's setting (DESIGN.md §2) lives here, with the project's
default where the paper is silent. All lengths are metres, all angles radians, time is
counted in env steps.

Invalid values raise :class:`ValueError` naming the field and the value, e.g.::

    >>> EnvConfig(n_robots=0)
    Traceback (most recent call last):
    ...
    ValueError: EnvConfig.n_robots must be an integer >= 1, got 0

A bound derived from other fields names them and their values, and says when the value
refused is the field's default (``EnvConfig(arena_size=1.0)``: "EnvConfig.goal_tolerance
must be a finite number > 0.0 and <= (arena_size - 2·(robot_radius +
placement_clearance)) / 2 = 0.25 (arena_size = 1.0, robot_radius = 0.2,
placement_clearance = 0.05), got 0.5 (its default)").

Use :meth:`EnvConfig.replace` (or ``dataclasses.replace``) to derive variants; unknown
field names are rejected rather than ignored.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from mrpp_env._util.validation import (
    check_bool,
    check_choice,
    check_float,
    check_int,
    derived,
    fail,
)
from mrpp_env.limits import check_memory

MapType = Literal["simple", "complex"]
Placement = Literal["random", "grid"]
Planner = Literal["visibility", "grid"]
GoalObservation = Literal["clipped", "exact"]

MAP_TYPES: tuple[str, ...] = ("simple", "complex")
PLACEMENTS: tuple[str, ...] = ("random", "grid")
PLANNERS: tuple[str, ...] = ("visibility", "grid")
GOAL_OBSERVATIONS: tuple[str, ...] = ("clipped", "exact")
ExpertKnowledge = Literal["full", "own", "own-memory", "1-hop", "1-hop-memory"]
EXPERT_KNOWLEDGE: tuple[str, ...] = ("full", "own", "own-memory", "1-hop", "1-hop-memory")


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the per-robot reward shaping (used by RL, ignored by imitation).

    For a live robot the reward of one step is::

        r = progress * (d_prev - d_now)      # geodesic progress towards the goal, metres
          + goal * reached_now               # one-off bonus on the step the goal is reached
          - collision * collided             # contact that disturbed the commanded move
          - time                             # per-step cost while the robot is live
          - revisit * revisited_now          # moved back onto a recent position

    ``d`` is the geodesic distance of :mod:`mrpp_env.planner` on the static map.
    *revisited*: the robot moved in this step (by more than ``l_step / 2``) and ended
    within ``l_step / 2`` of where it was 2 to ``revisit_window`` steps before — an
    oscillation or a small circle. Progress alone pays such a robot ~0 whatever it does
    (what the fine-tuning issue measured: 95–97 % of the robots that miss their goal
    wander); ``revisit`` (default 0: off) makes it cost.
    """

    progress: float = 1.0
    goal: float = 10.0
    collision: float = 0.5
    time: float = 0.01
    revisit: float = 0.0
    revisit_window: int = 8

    def __post_init__(self) -> None:
        for name in ("progress", "goal", "collision", "time", "revisit"):
            check_float("RewardConfig", name, getattr(self, name), 0.0, strict=False)
        check_int("RewardConfig", "revisit_window", self.revisit_window, 2)

    @classmethod
    def from_dict(cls, data: Any, owner: str = "EnvConfig", name: str = "reward") -> RewardConfig:
        """A RewardConfig from a dict of its fields; a non-dict or an unknown key raises
        ``ValueError`` naming ``{owner}.{name}`` and the value (bad values of known keys
        raise ``RewardConfig.<key> must be ...``)."""
        known = tuple(f.name for f in dataclasses.fields(cls))
        if not isinstance(data, Mapping) or not all(isinstance(k, str) for k in data):
            fail(owner, name, f"a RewardConfig or a dict with keys from {known}", data)
        unknown = sorted(set(data) - set(known))
        if unknown:
            fail(owner, name, f"a dict with keys from {known} (unknown: {unknown})", dict(data))
        return cls(**data)


@dataclass(frozen=True)
class EnvConfig:
    """All parameters of one MRPP world and its robots.

    World
        ``arena_size`` (20 m square, walls on the border), ``n_obstacles`` rectangles of
        length drawn uniformly from ``obstacle_lengths`` and width ``obstacle_width``.
        ``map_type`` "simple": angle 0, pi/2, pi with p = 1/4, 1/2, 1/4 (the paper's
        (pi/2)·B(2, 0.5) on {0, 1, 2}); "complex": angle ~ U(0, 2 pi).
    Robots
        ``n_robots`` discs of ``robot_radius``. ``placement`` "random": starts and goals
        uniform in free space with ``placement_clearance`` beyond the radius from
        obstacles and teammates; "grid": starts on a lattice of ``grid_spacing`` (random
        offset), the ``n_robots`` free lattice points nearest a random anchor (a compact
        team), goals as in "random".
    Motion
        Each step moves a robot ``l_step`` along one of 8 world directions (or stops); a
        robot within ``goal_tolerance`` (Euclidean) of its goal has reached it, is
        terminated and parks. ``max_cycles`` steps, then truncation.
        ``physics_substeps`` pymunk substeps per step, then ``settle_substeps`` with all
        velocities zero that push out residual contact penetration.
        ``physics_fast_path``: a step in which no robot can touch anything skips pymunk
        (same positions bit for bit; after later contacts, equal to ~1e-6 m, not bit
        for bit: :mod:`mrpp_env.physics`, *Fast path*); ``False`` always steps pymunk.
    Sensing
        ``lidar_rays`` rays evenly over 360 degrees (ray k at angle 2 pi k / rays from +x,
        counter-clockwise) up to ``lidar_range``; the field of view ``r_fov`` bounds the
        local map (``local_map_size`` cells per side, covering +-r_fov), the goal
        channel and teammate visibility; ``r_com`` is the communication radius (edge iff
        distance < r_com). ``map_fov_arc`` also draws the max-range FOV arc of rays
        that hit nothing into map channel 0 (the paper's "boundaries of the field of
        view" read literally); by default channel 0 holds only lidar hits.
        ``goal_observation`` "clipped" (the paper's, the default): a goal beyond
        ``r_fov`` is seen as its direction only (the ``goal`` vector shortened to
        ``r_fov``, the goal channel's border cell along the bearing at 1.0); "exact": a
        robot tracking a goal knows where it is — the ``goal`` vector is the true offset
        and the border cell holds ``r_fov / distance`` (in (0, 1)), so the map encodes
        the distance too (:func:`mrpp_env.observation.decode_goal_channel`).
        ``trail_length`` (beyond the paper; default 0: off, the paper's 3-channel map):
        ``T > 0`` adds a 4th local-map channel, the robot's own trail — its positions
        at the start of each of its last ``T`` steps, newest 1.0 down to ``1/T``
        (:mod:`mrpp_env.observation`), a memory a policy can use against wandering and
        oscillation. :attr:`map_channels` is then 4. ``to_dict`` leaves the field out
        at 0, so default configs (data set manifests, presets) are unchanged.
        ``memory_scale`` (beyond the paper; default 0: off): ``S > 0`` adds a local-map
        channel (after the trail's), the robot's *obstacle memory* — every lidar hit
        it has recorded in the episode (this step's included), drawn on a d × d map
        around it with cells ``S`` times the local map's, so it covers ``±S·r_fov``
        (:mod:`mrpp_env.obstacle_memory`): a map memory of its own view, which the
        knowing expert ``"own-memory"`` measures. ``to_dict`` leaves it out at 0.
    Expert
        ``planner`` "visibility" (exact geodesic over obstacles inflated by
        ``robot_radius + planner_margin``) or "grid" (the paper's planner on a
        ``grid_resolution`` grid). The 0.1 m margin keeps the expert out of gaps
        narrower than 2·(r + margin) = 0.6 m, which a greedy 8-direction, 0.5 m-step
        robot rarely threads: measured over 48 expert episodes (30 and 40 obstacles,
        both map types and placements, seeds 2000–2011) the team reaches 93.5 % of its
        goals with a 0.02 m margin, 94.9 % with 0.05 m, 96.9 % with 0.1 m
        (``python benchmarks/expert_success.py`` reruns this). ``expert_labels``
        computes the expert action of every live robot each step into ``infos`` (9
        distance queries per robot). ``expert_knowledge`` (beyond the paper, a
        diagnostic; :mod:`mrpp_env.knowledge`): "full" (default) plans the labels on the
        global map; "own" with only the obstacles the robot's lidar hits now;
        "own-memory" with those it has hit at any step of the episode, "1-hop" /
        "1-hop-memory" with its communication neighbours' hits too (one planner build
        per live robot per step). The geodesic distances (rewards, metrics) stay
        global. ``to_dict`` leaves it out at "full".
    Limits (:mod:`mrpp_env.limits`; a ``ValueError`` naming the field, at once)
        *Memory*: a config whose estimated working set (observation spaces and
        observations, lidar, N × N neighbour arrays, the planner, the grid-placement
        lattice) exceeds ``mrpp_env.limits.MEMORY_LIMIT_BYTES`` (8 GiB) is refused here,
        naming the largest term's field (``lidar_rays=10**8``, ``local_map_size=100000``,
        ``n_robots=10**6``, ``arena_size=1e5`` with grid placement would otherwise die
        of MemoryError after seconds). *Goal tolerance*: at most half the placement box,
        ``(arena_size - 2·(robot_radius + placement_clearance)) / 2``, so every start
        keeps at least 21 % of the box farther than ``goal_tolerance`` for its goal.
        *Generation*: :func:`mrpp_env.generate_world` refuses, before its first attempt,
        more obstacles than leave 30 % of the arena free (about 170 in the default
        20 m arena: beyond, some goal is always walled off) and more robots than cover
        30 % of the free area (about 590 here), see :mod:`mrpp_env.limits`. Big but
        feasible worlds (e.g. 240 robots, 80 m, 480 obstacles) pass every limit.
    """

    arena_size: float = 20.0
    n_obstacles: int = 30
    obstacle_lengths: tuple[float, ...] = (1.0, 2.0, 3.0)
    obstacle_width: float = 0.5
    map_type: MapType = "simple"
    placement: Placement = "random"
    n_robots: int = 15
    robot_radius: float = 0.2
    placement_clearance: float = 0.05
    grid_spacing: float = 3.0
    l_step: float = 0.5
    goal_tolerance: float = 0.5
    max_cycles: int = 100
    lidar_rays: int = 360
    lidar_range: float = 5.0
    r_fov: float = 5.0
    r_com: float = 5.0
    local_map_size: int = 40
    map_fov_arc: bool = False
    goal_observation: GoalObservation = "clipped"
    trail_length: int = 0
    memory_scale: int = 0
    planner: Planner = "visibility"
    planner_margin: float = 0.1
    grid_resolution: float = 0.05
    expert_labels: bool = True
    expert_knowledge: ExpertKnowledge = "full"
    physics_substeps: int = 20
    settle_substeps: int = 3
    physics_fast_path: bool = True
    max_world_attempts: int = 100
    reward: RewardConfig = field(default_factory=RewardConfig)

    def __post_init__(self) -> None:
        o = "EnvConfig"
        check_float(o, "arena_size", self.arena_size, 0.0)
        check_int(o, "n_obstacles", self.n_obstacles, 0)
        lengths = self.obstacle_lengths
        if not isinstance(lengths, tuple) or not lengths:
            fail(o, "obstacle_lengths", "a non-empty tuple of positive numbers", lengths)
        for k, length in enumerate(lengths):
            check_float(o, f"obstacle_lengths[{k}]", length, 0.0)
        check_float(o, "obstacle_width", self.obstacle_width, 0.0)
        check_choice(o, "map_type", self.map_type, MAP_TYPES)
        check_choice(o, "placement", self.placement, PLACEMENTS)
        check_int(o, "n_robots", self.n_robots, 1)
        arena, radius, clearance = self.arena_size, self.robot_radius, self.placement_clearance
        quarter = derived("arena_size / 4", arena / 4, arena_size=arena)
        self._check_derived("robot_radius", high=quarter)
        check_float(o, "placement_clearance", clearance, 0.0, strict=False)
        self._check_derived(
            "grid_spacing", low=derived("2·robot_radius", 2 * radius, robot_radius=radius)
        )
        self._check_derived("l_step", high=derived("arena_size / 2", arena / 2, arena_size=arena))
        box = derived(
            "(arena_size - 2·(robot_radius + placement_clearance)) / 2",
            (arena - 2 * (radius + clearance)) / 2,
            arena_size=arena,
            robot_radius=radius,
            placement_clearance=clearance,
        )
        self._check_derived("goal_tolerance", high=box)
        check_int(o, "max_cycles", self.max_cycles, 1)
        check_int(o, "lidar_rays", self.lidar_rays, 1)
        check_float(o, "lidar_range", self.lidar_range, 0.0)
        check_float(o, "r_fov", self.r_fov, 0.0)
        check_float(o, "r_com", self.r_com, 0.0)
        check_int(o, "local_map_size", self.local_map_size, 1)
        check_bool(o, "map_fov_arc", self.map_fov_arc)
        check_choice(o, "expert_knowledge", self.expert_knowledge, EXPERT_KNOWLEDGE)
        check_choice(o, "goal_observation", self.goal_observation, GOAL_OBSERVATIONS)
        check_int(o, "trail_length", self.trail_length, 0)
        check_int(o, "memory_scale", self.memory_scale, 0)
        check_choice(o, "planner", self.planner, PLANNERS)
        check_float(o, "planner_margin", self.planner_margin, 0.0, strict=False)
        self._check_derived("grid_resolution", high=quarter)
        check_bool(o, "expert_labels", self.expert_labels)
        check_int(o, "physics_substeps", self.physics_substeps, 1)
        check_int(o, "settle_substeps", self.settle_substeps, 0)
        check_bool(o, "physics_fast_path", self.physics_fast_path)
        check_int(o, "max_world_attempts", self.max_world_attempts, 1)
        if not isinstance(self.reward, RewardConfig):
            fail(o, "reward", "a RewardConfig", self.reward)
        check_memory(self)

    def _check_derived(self, name: str, low: Any = 0.0, high: Any = None) -> None:
        """``check_float`` of field ``name`` against bounds derived from other fields
        (:func:`mrpp_env._util.validation.derived`): the message names them and their values,
        and says when the failing value is the field's default."""
        default = next(f.default for f in dataclasses.fields(self) if f.name == name)
        check_float("EnvConfig", name, getattr(self, name), low, high=high, default=default)

    @property
    def n_actions(self) -> int:
        """Size of the discrete action space: 8 directions + stop."""
        return 9

    @property
    def map_cell_size(self) -> float:
        """Edge length (metres) of one local-map cell: 2 r_fov / d."""
        return 2.0 * self.r_fov / self.local_map_size

    @property
    def map_channels(self) -> int:
        """Channels ``C`` of the local map (``(C, d, d)``): 3 (obstacles, teammates,
        goal), one more with the own-trail channel (``trail_length > 0``) and one more
        with the obstacle memory (``memory_scale > 0``)."""
        return 3 + int(self.trail_length > 0) + int(self.memory_scale > 0)

    @property
    def trail_channel(self) -> int | None:
        """Index of the own-trail channel (3), None when ``trail_length`` is 0."""
        return 3 if self.trail_length else None

    @property
    def memory_channel(self) -> int | None:
        """Index of the obstacle-memory channel (the last one), None when
        ``memory_scale`` is 0."""
        return self.map_channels - 1 if self.memory_scale else None

    @property
    def memory_grid_size(self) -> int:
        """``G``: cells per side of the world grid that stores the obstacle memory,
        ``ceil(arena_size / map_cell_size)`` (:mod:`mrpp_env.obstacle_memory`)."""
        return max(1, math.ceil(self.arena_size / self.map_cell_size - 1e-9))

    def channel_fields(self) -> str:
        """The fields that set :attr:`map_channels`, for messages:
        ``"trail_length=T, memory_scale=S"``."""
        return ", ".join(f"{name}={getattr(self, name)!r}" for name in OBSERVATION_EXTRAS)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict of every field (``reward`` as a nested dict), except those of
        :data:`OMITTED_AT_DEFAULT` at their off value (``trail_length`` and
        ``memory_scale`` 0, ``expert_knowledge`` "full"): fields added beyond the paper are left out there,
        so the dicts (and hashes) of existing configs stay the same."""
        out = dataclasses.asdict(self)
        out["obstacle_lengths"] = list(self.obstacle_lengths)
        for name, off in OMITTED_AT_DEFAULT.items():
            if out[name] == off:
                del out[name]
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EnvConfig:
        """Inverse of :meth:`to_dict` (a missing field takes its default); unknown keys
        raise ``ValueError``."""
        data = dict(data)
        if "obstacle_lengths" in data:
            data["obstacle_lengths"] = tuple(data["obstacle_lengths"])
        return cls().replace(**data)

    def replace(self, **overrides: Any) -> EnvConfig:
        """Return a copy with ``overrides`` applied; unknown names raise ``ValueError``.

        A ``reward`` override may be a :class:`RewardConfig` or a dict of its fields.
        """
        known = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"EnvConfig has no field(s) {unknown}; known fields: {sorted(known)}")
        reward = overrides.get("reward")
        if reward is not None and not isinstance(reward, RewardConfig):
            overrides["reward"] = RewardConfig.from_dict(reward)
        return dataclasses.replace(self, **overrides)


OMITTED_AT_DEFAULT: dict[str, Any] = {
    "trail_length": 0,
    "memory_scale": 0,
    "expert_knowledge": "full",
}
"""Fields that :meth:`EnvConfig.to_dict` leaves out at these (off) values."""

OBSERVATION_EXTRAS: tuple[str, ...] = ("trail_length", "memory_scale")
"""The observation fields beyond the paper that a network's input depends on (extra
local-map channels): a run trained with them records them, and its policy carries them
into every env it is evaluated in (``mrpp_agents.policies.registry``)."""

STOP_ACTION: int = 8
"""Index of the stop action; 0..7 are the directions n·pi/4 counter-clockwise from +x."""
