"""Capability: a memory channel — the own trail (``EnvConfig.trail_length``) or the
obstacle memory (``EnvConfig.memory_scale``) — lets a policy escape where a memoryless
one oscillates (issue 29, item 1).

World pair
    One robot under a long straight wall (12.5 m of a 16 m arena, far longer than the
    2·r_fov = 4 m local map) with its goal straight above the wall's middle. One end of
    the wall meets the arena border (closed), the other leaves a 3.5 m gap (open); the
    two worlds are mirror images. In the middle region the robot sees the same wall
    wherever it stands, so a memoryless policy's move there depends only on the goal
    bearing, the same in both worlds: whichever way it starts, in one world it walks
    to the closed end, and coming back it meets the bearings at which it chose to walk
    there, so it turns round again — it oscillates. A policy that sees its own trail
    can learn "keep going away from where you came from"; one that remembers the
    obstacles it has seen can learn "go away from the closed end I have seen" (on its
    ±8 m memory map, in 2 m cells, the arena border there and the wall it walked along).
Demonstrations
    The package's expert on both worlds from 11 starts along the wall, each once
    directly and once after a scripted excursion that drives the robot to the closed
    end first (only the expert's states are kept: the turn at the closed end and the
    walk back). The same states train both policies; the control has channel 3 (the
    memory) zeroed in training and in closed loop, so it differs only by the memory.
Policies
    A tiny :class:`~mrpp_agents.nn.PolicyNet` (CNN, encoder (8, 16, 32), 32 features,
    8 × 8 map), 300 Adam steps; closed loop is :func:`mrpp_env.run_episode` with
    :class:`~mrpp_agents.policies.protocol.TorchPolicy` from the middle of the wall.

Measured (seed 0, one thread, ~15 s per memory): memory policy SR 1 in both worlds
(revisit rate 0.0 and 0.08: it turns once at the closed end), memoryless SR 0 in both
(revisit rate 0.92: it oscillates in place). Over torch seeds 1-5 the trail policy
reached the goal in both worlds with 4 of 5 seeds (one missed the closed-end world),
the obstacle-memory policy with 5 of 5 (revisit rates 0.0 and 0.08 each time), the
memoryless ones with none (revisit rates 0.92-0.97).
"""

from __future__ import annotations

import numpy as np
import pytest

import mrpp_env
from mrpp_env import EnvConfig, WorldLayout

torch = pytest.importorskip("torch")

from mrpp_agents.nn import PolicyNet  # noqa: E402
from mrpp_agents.policies.protocol import TorchPolicy  # noqa: E402

W, WALL_Y, GAP = 16.0, 6.5, 3.5
BASE = EnvConfig(
    arena_size=W,
    n_obstacles=1,
    n_robots=1,
    r_fov=2.0,
    lidar_range=2.0,
    lidar_rays=32,
    r_com=2.0,
    local_map_size=8,
    max_cycles=60,
    physics_substeps=4,
    settle_substeps=1,
)
MOVE = {+1: 0, -1: 4}  # action towards +x / -x
MEMORIES = {  # the memory channel under test: the last of 4
    "trail": BASE.replace(trail_length=8),
    "obstacles": BASE.replace(memory_scale=4),  # +-8 m in 2 m cells
}


def _world(open_side: int, x0: float) -> WorldLayout:
    """The wall open on the +x (``open_side=1``) or -x side, the robot at ``x0``."""
    length = W - GAP
    cx = length / 2 if open_side > 0 else W - length / 2
    return WorldLayout(
        np.array([[cx, WALL_Y, length, 0.5, 0.0]]),
        np.array([[x0, 5.5]]),
        np.array([[W / 2, 8.5]]),
    )


def _demonstrations(env) -> tuple[torch.Tensor, torch.Tensor]:
    maps, labels = [], []
    for side in (1, -1):
        closed_end = 0.0 if side > 0 else W
        for x0 in np.linspace(3.0, 13.0, 11):
            for excursion in (False, True):
                observations, infos = env.reset(options={"layout": _world(side, float(x0))})
                while env.agents:
                    if excursion and abs(env.positions[0, 0] - closed_end) < 1.2:
                        excursion = False  # the closed end is in view: the expert takes over
                    if excursion:
                        action = MOVE[-side]
                    else:
                        maps.append(observations["robot_0"]["local_map"])
                        action = infos["robot_0"]["expert_action"]
                        labels.append(action)
                    observations, _, _, _, infos = env.step({"robot_0": action})
    return torch.from_numpy(np.stack(maps)), torch.tensor(labels)


class _ZeroMemory(torch.nn.Module):
    """The memoryless control: ``net`` with map channel 3 (the memory) zeroed."""

    def __init__(self, net: PolicyNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, local_map, edge_index, edge_attr):
        local_map = local_map.clone()
        local_map[:, 3] = 0.0
        return self.net(local_map, edge_index, edge_attr)


def _train(maps: torch.Tensor, labels: torch.Tensor, steps: int = 300) -> PolicyNet:
    torch.manual_seed(0)
    net = PolicyNet("cnn", features=32, map_size=8, encoder_channels=(8, 16, 32), in_channels=4)
    optimizer = torch.optim.Adam(net.parameters(), lr=3e-3)
    draw = torch.Generator().manual_seed(0)
    edge_index, edge_attr = torch.zeros(2, 0, dtype=torch.long), torch.zeros(0, 2)
    for _ in range(steps):
        batch = torch.randint(0, len(maps), (64,), generator=draw)
        loss = torch.nn.functional.cross_entropy(
            net(maps[batch], edge_index, edge_attr), labels[batch]
        )
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return net.eval()


@pytest.mark.parametrize("memory", sorted(MEMORIES))
def test_a_memory_channel_lets_a_policy_escape_where_a_memoryless_one_oscillates(memory) -> None:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        env = mrpp_env.parallel_env(MEMORIES[memory])
        maps, labels = _demonstrations(env)
        assert maps.shape[1:] == (4, 8, 8) and maps[:, 3].any()
        memoryless_maps = maps.clone()
        memoryless_maps[:, 3] = 0.0
        policies = {
            "memory": TorchPolicy(_train(maps, labels)),
            "memoryless": TorchPolicy(_ZeroMemory(_train(memoryless_maps, labels)).eval()),
        }
        results = {
            (name, side): mrpp_env.run_episode(env, policy, options={"layout": _world(side, W / 2)})
            for name, policy in policies.items()
            for side in (1, -1)
        }
    finally:
        torch.set_num_threads(threads)
    sr = {key: r.success_rate for key, r in results.items()}
    revisits = {key: r.revisit_rate for key, r in results.items()}
    summary = f"SR {sr}, revisit rate {revisits}"
    assert sr[("memory", 1)] == sr[("memory", -1)] == 1.0, summary
    assert min(sr[("memoryless", 1)], sr[("memoryless", -1)]) == 0.0, summary
    worst = {name: max(revisits[(name, 1)], revisits[(name, -1)]) for name in policies}
    assert worst["memoryless"] > 0.5 > worst["memory"], summary
