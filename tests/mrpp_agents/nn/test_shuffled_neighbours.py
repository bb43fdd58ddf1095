"""The shuffled-neighbour control seen by the networks (:mod:`mrpp_agents.data.controls`):
a team's outputs do not depend on its other robots' maps, and a task that needs a
neighbour's view is learnt with real neighbours and not under the control."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
from nn_support import GNNS, R_COM, TINY_MAP, build, informant_task, make_batch  # noqa: E402

from mrpp_agents.data.controls import shuffled_senders  # noqa: E402
from mrpp_agents.nn import PolicyNet  # noqa: E402


@pytest.mark.parametrize("hops", [1, 2, 3])
@pytest.mark.parametrize("name", GNNS)
def test_a_teams_outputs_ignore_its_neighbours_maps_under_the_control(name, hops):
    """hops + 1 teams (the fewest the control accepts): flipping the map of one robot of
    team 0 changes its teammates' logits with their own neighbours (by 1e-4 to 4e-4 at
    initialisation), and leaves them unchanged under the control (measured: exactly;
    bound 1e-7), where the flip reaches team ``hops`` (team 0 is its donor) instead."""
    rng = np.random.default_rng(hops)
    sizes = [5] * (hops + 1)
    maps, ei, ea = make_batch(sizes, 4.0, rng)
    team = torch.repeat_interleave(torch.arange(len(sizes)), torch.tensor(sizes))
    j = 1
    teammates = [i for i in range(sizes[0]) if i != j]
    assert any(int(d) in teammates for d in ei[1][ei[0] == j]), "robot j must have a teammate"
    flipped = maps.clone()
    flipped[j] = 1.0 - flipped[j]
    net = build(name, hops)
    shuffled = shuffled_senders(ei, team, hops)
    with torch.no_grad():
        own = (net(maps, ei, ea) - net(flipped, ei, ea)).abs()
        control = (net(maps, shuffled, ea) - net(flipped, shuffled, ea)).abs()
    assert own[teammates].max() > 1e-5
    assert control[teammates].max() <= 1e-7
    donee = team == hops  # the team whose senders are team 0's robots
    assert control[donee].max() > 1e-5


def _accuracy_on_the_informant_task(neighbours: str, steps: int = 250) -> float:
    """GeoGNN (1 hop) trained as tests/mrpp_agents/nn/test_learning.py trains it, with
    the messages of ``neighbours`` in training and on 128 held-out teams."""

    def edges(ei: torch.Tensor, n: int) -> torch.Tensor:
        return ei if neighbours == "own" else shuffled_senders(ei, torch.arange(n) // 3, 1)

    torch.manual_seed(0)
    net = PolicyNet("geognn", hops=1, map_size=TINY_MAP, r_com=R_COM)
    optimizer = torch.optim.Adam(net.parameters(), lr=3e-3)
    for step in range(steps):
        maps, ei, ea, labels, receivers = informant_task(32, seed=1000 + step)
        net.train()
        optimizer.zero_grad()
        logits = net(maps, edges(ei, len(maps)), ea)[receivers]
        torch.nn.functional.cross_entropy(logits, labels[receivers]).backward()
        optimizer.step()
    maps, ei, ea, labels, receivers = informant_task(128, seed=1)
    net.eval()
    with torch.no_grad():
        predicted = net(maps, edges(ei, len(maps)), ea).argmax(1)[receivers]
    return float((predicted == labels[receivers]).float().mean())


def test_the_control_removes_what_only_a_neighbour_knows():
    """The receiver's label is a function of its informant's map only. With its own
    neighbours GeoGNN reads it (>= 0.9; measured 0.97-1.0 over 3 seeds at 250 steps);
    under the control its informant is another team's, so it stays at chance (1/4;
    measured 0.20-0.22, bound 0.4). ~20 s on one thread (two threads on a busy
    two-core machine wait on each other: one is used and restored)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        own = _accuracy_on_the_informant_task("own")
        shuffled = _accuracy_on_the_informant_task("shuffled")
    finally:
        torch.set_num_threads(threads)
    assert own >= 0.9
    assert shuffled <= 0.4
