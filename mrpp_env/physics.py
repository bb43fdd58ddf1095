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

from mrpp_env.geometry import rectangle_corners

COLLISION_TOLERANCE: float = 1e-3
"""Metres of deviation from the commanded move that count as a collision."""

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
    """

    def __init__(
        self,
        obstacles: np.ndarray,
        arena_size: float,
        robot_radius: float,
        starts: np.ndarray,
        substeps: int = 20,
        settle_substeps: int = 3,
    ) -> None:
        self.substeps = int(substeps)
        self.settle_substeps = int(settle_substeps)
        self._dt = 1.0 / self.substeps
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
        moving = [
            (body, float(dx), float(dy))
            for body, (dx, dy), parked in zip(
                self._bodies, np.asarray(displacements, dtype=np.float64), self._parked
            )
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
        after = self.positions
        self._positions = after
        commanded = np.where(self._parked[:, None], 0.0, displacements)
        error = np.hypot(*(after - before - commanded).T)
        return after, error > COLLISION_TOLERANCE

    def park(self, index: int) -> None:
        """Make robot ``index`` a static obstacle for the rest of the episode."""
        if self._parked[index]:
            return
        body = self._bodies[index]
        body.velocity = (0.0, 0.0)
        body.body_type = pymunk.Body.STATIC
        self._space.reindex_shapes_for_body(body)
        self._parked[index] = True
