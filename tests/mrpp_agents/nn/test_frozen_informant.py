"""The informant task (``nn_support.informant_task``) under the frozen-encoder protocol of
the ``cpu`` preset (:mod:`mrpp_agents.frozen`): stage 1 trains an encoder end to end,
stage 2 trains only the head (interaction layers + action mapper) on its features,
computed in ``eval()`` mode and never updated.

The receiver's label is a function of the informant's map alone, so a head can only
learn it if the *frozen* features of the informant carry the mark's quadrant. An encoder
trained for each robot's own move (the ``cpu`` preset's stage-1 CNN) has no reason to
keep it; one trained with communication in the loop (GeoGNN end to end) has.

Measured with this test's settings (400 Adam steps per stage, 32 teams per batch) at
seeds 0, 1, 2: GeoGNN head on the own-label CNN encoder 0.66 / 0.50 / 0.75 (chance
0.25), on the end-to-end GeoGNN's encoder 0.98 / 0.99 / 1.00, GeoGNN end to end 1.00 at
every seed: the own-label stage 1 removes a third to a half of what the neighbours could
pass on. The test runs seed 0.
"""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from nn_support import R_COM, TINY_MAP, informant_task  # noqa: E402

from mrpp_agents.nn import PolicyNet  # noqa: E402

STEPS = 400


def _fit(net: PolicyNet, steps: int = STEPS, frozen_encoder: bool = False) -> None:
    """Adam on every robot's label (stage 1 and 2 alike); a frozen encoder stays in
    ``eval()`` mode with ``requires_grad`` off, as the feature cache is."""
    if frozen_encoder:
        net.encoder.requires_grad_(False)
    params = [p for p in net.parameters() if p.requires_grad]
    optimizer = torch.optim.Adam(params, lr=3e-3)
    for step in range(steps):
        maps, ei, ea, labels, _ = informant_task(32, seed=1000 + step)
        net.train()
        if frozen_encoder:
            net.encoder.eval()
        loss = torch.nn.functional.cross_entropy(net(maps, ei, ea), labels)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()


def _receiver_accuracy(net: PolicyNet) -> float:
    maps, ei, ea, labels, receivers = informant_task(128, seed=1)
    net.eval()
    with torch.no_grad():
        return (net(maps, ei, ea).argmax(1)[receivers] == labels[receivers]).float().mean().item()


def _head_on(stage1: PolicyNet, seed: int) -> float:
    torch.manual_seed(100 + seed)
    head = PolicyNet("geognn", hops=1, map_size=TINY_MAP, r_com=R_COM)
    head.encoder.load_state_dict(stage1.encoder.state_dict())
    before = {k: v.clone() for k, v in head.encoder.state_dict().items()}
    _fit(head, frozen_encoder=True)
    for k, v in head.encoder.state_dict().items():  # the features never changed
        assert torch.equal(v, before[k]), k
    return _receiver_accuracy(head)


def test_an_own_label_stage_1_hides_what_a_neighbour_needs_and_a_communicating_one_does_not():
    seed = 0
    torch.manual_seed(seed)
    own_label = PolicyNet("cnn", map_size=TINY_MAP, r_com=R_COM)
    _fit(own_label)
    torch.manual_seed(seed)
    end_to_end = PolicyNet("geognn", hops=1, map_size=TINY_MAP, r_com=R_COM)
    _fit(end_to_end)
    assert _receiver_accuracy(end_to_end) >= 0.95
    on_own_label = _head_on(own_label, seed)
    on_communicating = _head_on(end_to_end, seed)
    assert on_communicating >= 0.95  # the frozen protocol agrees with end to end
    assert on_own_label <= on_communicating - 0.2  # measured 0.66 vs 0.98
