"""Rigid-body contacts with pymunk 7 — the only module of the package that imports pymunk.

Model
    Obstacles are static convex polygons, the arena walls are static thick segments whose
    inner faces lie on the border of ``[0, W]²``, and each robot is a dynamic disc (mass
    1, infinite moment so it never spins, friction 0, elasticity 0).

Step
    One env step lasts one second of simulated time. Every live robot gets the velocity
    ``displacement / 1 s`` once, then ``substeps`` pymunk steps of ``1/substeps`` s run
    with no further control: a robot that meets an obstacle loses the normal component of
    its velocity and slides along the surface with the rest; robots that meet exchange
    momentum (perfectly inelastic). Unobstructed robots therefore move exactly their
    displacement. Then ``settle_substeps`` steps with all velocities zeroed push out the
    penetration that the discrete contact detection let through (pymunk integrates
    positions before detecting contacts, so one substep's travel can overlap). Velocities
    are zeroed at the end of the step: nothing carries momentum across env steps.

Fast path
    Before stepping pymunk, :func:`mrpp_env._sweep.team_move_clear` checks whether every
    robot's straight move keeps more than :data:`GLIDE_MARGIN` from every obstacle, the
    border and every other (moving or parked) robot for the whole step. If so, no contact
    can occur, and the step is done without pymunk's 23 substeps: each centre advances by
    the same ``substeps`` additions of ``velocity * dt`` that pymunk's integrator makes
    (so the positions are pymunk's bit for bit), the bodies are moved there, and, after
    a step that may have left contact records, ``collision_persistence + 1`` empty
    pymunk steps expire them as pymunk's own substeps would. What can differ from
    always stepping pymunk is the internal order of its broad-phase tree (bodies are
    placed instead of swept), hence the order in which a *later* contact's impulses are
    solved, and its iterative solver's answer depends on that order: positions after a
    later contact agree to the solver's tolerance (measured: first difference 4e-8 m,
    at most 3e-6 m over 1,800 random-walk steps; tested to 1e-4 m), not bit for bit.
    ``fast_path=False`` always steps pymunk.

Parking
    :meth:`PhysicsWorld.park` turns a robot's body static: it stays in the world as an
    obstacle and can no longer be pushed.

Collision report
    A robot *collided* in a step when contact changed where it ended: its final position
    differs from ``start + commanded displacement`` by more than
    :data:`COLLISION_TOLERANCE` (1 mm). This covers a robot blocked by an obstacle, a
    wall or a teammate, and a robot pushed while standing still; touching something while
    moving away from it does not count.
"""

from __future__ import annotations

import numpy as np
import pymunk

from mrpp_env._sweep import glide, team_move_clear
from mrpp_env.geometry import rectangle_corners

COLLISION_TOLERANCE: float = 1e-3
"""Metres of deviation from the commanded move that count as a collision."""

GLIDE_MARGIN: float = 1e-3
"""Metres of clearance beyond contact that every robot must keep throughout a step for
:class:`PhysicsWorld` to take the contact-free path (module docstring, *Fast path*)."""

_WALL_THICKNESS = 1.0


class PhysicsWorld:
    """pymunk world of one episode.

    Args:
        obstacles: (M, 5) obstacle rows ``[cx, cy, length, width, angle]``.
        arena_size: W in metres.
        robot_radius: disc radius in metres.
        starts: (N, 2) initial robot centres.
        substeps: pymunk steps with motion per env step.
        settle_substeps: extra zero-velocity steps per env step.
        fast_path: take the contact-free path when a step allows it (module docstring).

    ``steps`` and ``fast_steps`` count the env steps taken and those that took the fast
    path.
    """

    def __init__(
        self,
        obstacles: np.ndarray,
        arena_size: float,
        robot_radius: float,
        starts: np.ndarray,
        substeps: int = 20,
        settle_substeps: int = 3,
        fast_path: bool = True,
    ) -> None:
        self.substeps = int(substeps)
        self.settle_substeps = int(settle_substeps)
        self.fast_path = bool(fast_path)
        self.fast_steps = 0
        self.steps = 0
        self._dt = 1.0 / self.substeps
        self._arena = float(arena_size)
        self._radius = float(robot_radius)
        self._corners = np.ascontiguousarray(rectangle_corners(obstacles))
        self._boxes = np.concatenate(
            [self._corners.min(axis=1), self._corners.max(axis=1)], axis=1
        ).reshape(-1, 4)
        self._contact_records = False
        space = pymunk.Space()
        space.iterations = 10
        space.collision_slop = 1e-4
        space.collision_bias = 1e-12  # correct residual overlap in (almost) one substep
        static = space.static_body
        for corners in rectangle_corners(obstacles):
            shape = pymunk.Poly(static, [tuple(map(float, c)) for c in corners])
            shape.friction = 0.0
            space.add(shape)
        w = float(arena_size)
        h = _WALL_THICKNESS / 2
        for a, b in (
            ((-h, -h), (w + h, -h)),
            ((w + h, -h), (w + h, w + h)),
            ((w + h, w + h), (-h, w + h)),
            ((-h, w + h), (-h, -h)),
        ):
            shape = pymunk.Segment(static, a, b, h)
            shape.friction = 0.0
            space.add(shape)
        self._bodies: list[pymunk.Body] = []
        for x, y in np.asarray(starts, dtype=np.float64):
            body = pymunk.Body(1.0, float("inf"))
            body.position = (float(x), float(y))
            shape = pymunk.Circle(body, float(robot_radius))
            shape.friction = 0.0
            shape.elasticity = 0.0
            space.add(body, shape)
            self._bodies.append(body)
        self._space = space
        self._parked = np.zeros(len(self._bodies), dtype=bool)
        self._positions = self.positions

    @property
    def positions(self) -> np.ndarray:
        """(N, 2) float64 robot centres in metres, read from pymunk (a fresh array)."""
        return np.array([tuple(b.position) for b in self._bodies], dtype=np.float64)

    @property
    def parked(self) -> np.ndarray:
        """(N,) bool, robots whose bodies are static (a copy)."""
        return self._parked.copy()

    def step(self, displacements: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance one env step.

        Args:
            displacements: (N, 2) commanded moves in metres; rows of parked robots are
                ignored.

        Returns:
            ``(positions, collided)``: (N, 2) float64 centres after the step and (N,) bool.
        """
        before = self._positions
        commanded = np.where(self._parked[:, None], 0.0, np.asarray(displacements, np.float64))
        self.steps += 1
        if self.fast_path and team_move_clear(
            before, commanded, self._radius, GLIDE_MARGIN, self._corners, self._boxes,
            self._arena,
        ):  # fmt: skip
            after = self._glide(before, commanded)
            self.fast_steps += 1
        else:
            after = self._simulate(commanded)
        self._positions = after
        error = np.hypot(*(after - before - commanded).T)
        return after, error > COLLISION_TOLERANCE

    def _simulate(self, commanded: np.ndarray) -> np.ndarray:
        """pymunk's ``substeps + settle_substeps`` steps (module docstring, *Step*)."""
        moving = [
            (body, float(dx), float(dy))
            for body, (dx, dy), parked in zip(self._bodies, commanded, self._parked)
            if not parked
        ]
        for body, dx, dy in moving:
            body.velocity = (dx, dy)  # one second per env step
        space_step = self._space.step
        dt = self._dt
        for _ in range(self.substeps):
            space_step(dt)
        for _ in range(self.settle_substeps):
            for body, _, _ in moving:
                body.velocity = (0.0, 0.0)
            space_step(dt)
        for body, _, _ in moving:
            body.velocity = (0.0, 0.0)
        self._contact_records = True
        return self.positions

    def _glide(self, before: np.ndarray, commanded: np.ndarray) -> np.ndarray:
        """The contact-free step (module docstring, *Fast path*): pymunk's position
        integration ``p += v * dt`` repeated ``substeps`` times, written out."""
        after = np.empty_like(before)
        glide(before, commanded * self._dt, self.substeps, after)
        for i in np.flatnonzero(commanded.any(axis=1)):
            self._bodies[i].position = (float(after[i, 0]), float(after[i, 1]))
        if self._contact_records:
            for _ in range(self._space.collision_persistence + 1):
                self._space.step(self._dt)  # (every velocity is 0: nothing moves)
            self._contact_records = False
        return after

    def park(self, index: int) -> None:
        """Make robot ``index`` a static obstacle for the rest of the episode."""
        if self._parked[index]:
            return
        body = self._bodies[index]
        body.velocity = (0.0, 0.0)
        body.body_type = pymunk.Body.STATIC
        self._space.reindex_shapes_for_body(body)
        self._parked[index] = True
