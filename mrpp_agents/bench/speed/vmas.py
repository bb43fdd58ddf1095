"""The mrpp benchmark scene rebuilt in VMAS, for the env speed comparison.

Needs the optional ``vmas`` package (``pip install mrpp-geognn[bench]``); importing this
module without it raises ``ImportError`` naming that extra.

The scene mirrors one mrpp world (see :mod:`mrpp_env.geometry` for the obstacle rows):

* ``n_agents`` disc agents (``Sphere(radius)``, default 15 × 0.2 m), holonomic VMAS
  dynamics, placed at the mrpp world's start positions (the same in every batched env);
* every obstacle row ``[cx, cy, length, width, angle]`` of the mrpp world as a fixed
  landmark (``movable=False``, ``collide=True``, ``Box(length, width)`` rotated by
  ``angle``);
* the four arena walls as fixed ``Line`` landmarks (the mrpp lidar hits the walls too;
  ``walls=False`` leaves them out);
* one ``vmas.simulator.sensors.Lidar`` per agent (``n_rays`` rays over 360°, range
  ``max_range``, default 360 rays × 5 m) that sees every other entity.

The mrpp arena is ``[0, W]²``; VMAS worlds are centred at the origin, so every position is
shifted by ``-W/2``. Observations are ``[pos (2), vel (2), lidar (n_rays)]`` per agent;
rewards are zero and the scenario never finishes by itself (:func:`measure_vmas` resets
it every 100 steps, like the mrpp env's ``max_cycles``). Actions are random and
continuous, on CPU with one torch thread; a batched step call of ``num_envs``
environments counts as ``num_envs`` env-steps.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import torch

try:
    from vmas.simulator.core import Agent, Box, Landmark, Line, Sphere, World
    from vmas.simulator.scenario import BaseScenario
    from vmas.simulator.sensors import Lidar
except ImportError as error:  # pragma: no cover - depends on the installation
    raise ImportError(
        f"the VMAS comparison needs vmas: pip install 'mrpp-geognn[bench]' ({error})"
    ) from error

MAX_CYCLES = 100
"""The VMAS scene is reset every this many step calls (the mrpp env's ``max_cycles``)."""


class MRPPScene(BaseScenario):
    """VMAS scenario: disc agents with a 360-ray lidar among the fixed boxes of an mrpp world.

    ``make_world`` keyword arguments (pass them to ``vmas.make_env``):

    * ``obstacles`` — (M, 5) mrpp obstacle rows in the ``[0, W]²`` frame (required);
    * ``starts`` — (N, 2) agent start positions in the ``[0, W]²`` frame (required);
    * ``arena_size`` — W in metres (default 20.0);
    * ``agent_radius`` (0.2), ``n_rays`` (360), ``max_range`` (5.0), ``walls`` (True).

    **Shapes** — observation per agent ``(num_envs, 4 + n_rays)``; reward per agent
    ``(num_envs,)``; done ``(num_envs,)`` bool (always False).
    """

    def make_world(self, batch_dim: int, device: torch.device, **kwargs: Any) -> World:
        obstacles = np.asarray(kwargs.pop("obstacles"), dtype=np.float64).reshape(-1, 5)
        starts = np.asarray(kwargs.pop("starts"), dtype=np.float64).reshape(-1, 2)
        arena_size = float(kwargs.pop("arena_size", 20.0))
        agent_radius = float(kwargs.pop("agent_radius", 0.2))
        n_rays = int(kwargs.pop("n_rays", 360))
        max_range = float(kwargs.pop("max_range", 5.0))
        walls = bool(kwargs.pop("walls", True))
        if kwargs:
            raise ValueError(f"MRPPScene got unknown make_world argument(s) {sorted(kwargs)}")

        half = arena_size / 2
        world = World(batch_dim, device)
        for i in range(len(starts)):
            world.add_agent(
                Agent(
                    name=f"agent_{i}",
                    shape=Sphere(radius=agent_radius),
                    collide=True,
                    sensors=[Lidar(world, n_rays=n_rays, max_range=max_range, render=False)],
                )
            )
        for k, (_, _, length, width, _) in enumerate(obstacles):
            world.add_landmark(
                Landmark(
                    name=f"obstacle_{k}",
                    shape=Box(length=float(length), width=float(width)),
                    movable=False,
                    collide=True,
                )
            )
        # Walls: segment centre (x, y) and angle, in the centred frame.
        wall_poses = [(0.0, -half, 0.0), (half, 0.0, math.pi / 2), (0.0, half, 0.0)]
        wall_poses.append((-half, 0.0, math.pi / 2))
        if walls:
            for k in range(4):
                world.add_landmark(
                    Landmark(
                        name=f"wall_{k}", shape=Line(length=arena_size), movable=False, collide=True
                    )
                )
        else:
            wall_poses = []

        def tensor(values: Any) -> torch.Tensor:
            return torch.tensor(np.asarray(values), dtype=torch.float32, device=device)

        self._start_pos = tensor(starts - half)  # (N, 2)
        self._obstacle_pos = tensor(obstacles[:, :2] - half)  # (M, 2)
        self._obstacle_rot = tensor(obstacles[:, 4:5])  # (M, 1)
        self._wall_pos = tensor([p[:2] for p in wall_poses]).reshape(-1, 2)  # (4, 2) or (0, 2)
        self._wall_rot = tensor([p[2:] for p in wall_poses]).reshape(-1, 1)  # (4, 1) or (0, 1)
        self._zero = torch.zeros(batch_dim, device=device)
        return world

    def reset_world_at(self, env_index: int | None = None) -> None:
        landmarks = self.world.landmarks
        n_obstacles = self._obstacle_pos.shape[0]
        for k, agent in enumerate(self.world.agents):
            agent.set_pos(self._start_pos[k], batch_index=env_index)
        for k in range(n_obstacles):
            landmarks[k].set_pos(self._obstacle_pos[k], batch_index=env_index)
            landmarks[k].set_rot(self._obstacle_rot[k], batch_index=env_index)
        for k in range(self._wall_pos.shape[0]):
            landmarks[n_obstacles + k].set_pos(self._wall_pos[k], batch_index=env_index)
            landmarks[n_obstacles + k].set_rot(self._wall_rot[k], batch_index=env_index)

    def observation(self, agent: Agent) -> torch.Tensor:
        """``(num_envs, 4 + n_rays)``: position, velocity, lidar ranges (metres)."""
        return torch.cat([agent.state.pos, agent.state.vel, agent.sensors[0].measure()], dim=-1)

    def reward(self, agent: Agent) -> torch.Tensor:
        """``(num_envs,)`` zeros: the benchmark only measures speed."""
        return self._zero

    def done(self) -> torch.Tensor:
        """``(num_envs,)`` all False: episodes end by the benchmark's reset."""
        return torch.zeros(self.world.batch_dim, dtype=torch.bool, device=self.world.device)


def make_vmas_env(
    obstacles: np.ndarray,
    starts: np.ndarray,
    num_envs: int = 1,
    seed: int = 0,
    arena_size: float = 20.0,
    agent_radius: float = 0.2,
    n_rays: int = 360,
    max_range: float = 5.0,
    walls: bool = True,
) -> Any:
    """``vmas.make_env`` of :class:`MRPPScene` on CPU with continuous actions."""
    import vmas

    return vmas.make_env(
        MRPPScene(),
        num_envs=num_envs,
        device="cpu",
        continuous_actions=True,
        seed=seed,
        obstacles=obstacles,
        starts=starts,
        arena_size=arena_size,
        agent_radius=agent_radius,
        n_rays=n_rays,
        max_range=max_range,
        walls=walls,
    )


def time_vmas(
    obstacles: np.ndarray, starts: np.ndarray, num_envs: int, calls: int, seed: int
) -> dict[str, Any]:
    """Time ``calls`` VMAS step calls of the scene with ``num_envs`` batched envs (only
    ``env.step`` is timed, after one warm-up step)."""
    env = make_vmas_env(obstacles, starts, num_envs=num_envs, seed=seed)
    env.reset()
    env.step(env.get_random_actions())  # warm-up
    step_time = 0.0
    for k in range(calls):
        if k and k % MAX_CYCLES == 0:
            env.reset()
        actions = env.get_random_actions()
        t0 = time.perf_counter()
        env.step(actions)
        step_time += time.perf_counter() - t0
    env_steps = calls * num_envs
    return {
        "num_envs": num_envs,
        "step_calls": calls,
        "step_time_s": step_time,
        "env_steps_per_s": env_steps / step_time,
        "agent_steps_per_s": env_steps * len(starts) / step_time,
        "ms_per_step_call": step_time / calls * 1e3,
    }


def measure_vmas(
    obstacles: np.ndarray,
    starts: np.ndarray,
    single_steps: int = 200,
    batched_steps: int = 20,
    batch: int = 32,
    seed: int = 0,
) -> dict[str, Any]:
    """The VMAS half of the env benchmark: ``single`` (num_envs=1) and ``batched``
    (num_envs=``batch``) timings of one mrpp world, with the versions (one torch thread)."""
    import vmas

    torch.set_num_threads(1)
    return {
        "version": vmas.__version__,
        "torch": torch.__version__,
        "obstacles": np.asarray(obstacles).tolist(),
        "starts": np.asarray(starts).tolist(),
        "single": time_vmas(obstacles, starts, 1, single_steps, seed),
        "batched": time_vmas(obstacles, starts, batch, batched_steps, seed),
    }
