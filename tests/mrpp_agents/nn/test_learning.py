"""Tests of :mod:`mrpp_agents.nn`: what the networks learn (random labels, a neighbour's
bearing, a neighbour's view) and whether they hear their neighbours at initialisation
(shapes, equivariance, bases, config: test_nn.py)."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
from nn_support import (  # noqa: E402
    GNNS,
    R_COM,
    SMALL_MAP,
    TINY_MAP,
    build,
    informant_task,
    make_batch,
    no_edges,
)

from mrpp_agents.nn import NETWORKS, PolicyNet  # noqa: E402

# -- learning ----------------------------------------------------------------------------


def overfit(net, maps, ei, ea, labels, steps: int) -> float:
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    for _ in range(steps):
        net.train()
        opt.zero_grad()
        torch.nn.functional.cross_entropy(net(maps, ei, ea), labels).backward()
        opt.step()
    net.eval()
    with torch.no_grad():
        return (net(maps, ei, ea).argmax(1) == labels).float().mean().item()


@pytest.mark.parametrize("name", NETWORKS)
def test_overfits_random_labels(name):
    """8 teams of 5 robots, random maps, random labels: >= 95 % training accuracy."""
    rng = np.random.default_rng(5)
    maps, ei, ea = make_batch([5] * 8, 6.0, rng)
    labels = torch.from_numpy(rng.integers(0, 9, maps.shape[0]))
    net = build(name, 2)
    assert overfit(net, maps, ei, ea, labels, steps=80) >= 0.95


def bearing_task(seed: int):
    """Blank maps, pairs of robots; the label is the octant of the partner's bearing.
    Every pair at bearing theta has a mirrored twin at -theta with the same distance, so
    only the sign of theta tells the two apart."""
    rng = np.random.default_rng(seed)
    half = 12
    theta = rng.uniform(0.05, np.pi - 0.05, half)
    theta = np.concatenate([theta, -theta])
    r = np.tile(rng.uniform(1.0, 4.5, half), 2)
    back = np.arctan2(-np.sin(theta), -np.cos(theta))
    nodes = np.arange(2 * len(theta))
    ei = torch.tensor(np.stack([nodes ^ 1, nodes]))  # 2k <-> 2k + 1
    ang = np.stack([theta, back], 1).reshape(-1)
    ea = torch.tensor(np.stack([np.repeat(r, 2), ang], 1), dtype=torch.float32)
    labels = torch.from_numpy(np.floor((ang + np.pi) / (np.pi / 4)).astype(np.int64) % 8)
    return torch.zeros(len(nodes), 3, SMALL_MAP, SMALL_MAP), ei, ea, labels


@pytest.mark.parametrize(
    ("name", "opts", "learns"),
    [
        ("ggnn", {}, True),
        ("geognn", {"angular_basis": "fourier"}, True),
        ("geognn", {"angular_basis": "legendre"}, False),  # blind to the sign of theta
    ],
)
def test_learns_neighbour_bearing(name, opts, learns):
    net = build(name, 1, **opts)
    acc = overfit(net, *bearing_task(6), steps=150)
    if learns:
        assert acc >= 0.95
    else:
        assert acc <= 0.6  # each mirrored pair of robots looks identical: at most 1/2


# -- hearing the neighbours ------------------------------------------------------------------

SIGNAL_VARIANTS = [
    ("graphsage", {}),
    ("magat", {}),
    ("ggnn", {}),
    ("geognn", {}),
    ("geognn", {"angular_basis": "fourier"}),
    ("geognn", {"edge_basis": "rbf"}),
    ("geognn", {"edge_basis": "none"}),
]


@pytest.fixture(scope="module")
def grid_teams():
    from mrpp_agents.evaluation.diagnostics import grid_snapshots

    return grid_snapshots(2, seed=0)


@pytest.mark.parametrize("hops", [1, 2, 3])
@pytest.mark.parametrize(("name", "opts"), SIGNAL_VARIANTS)
def test_every_gnn_hears_its_neighbours_at_init(grid_teams, name, opts, hops):
    """Dropping every edge of a real 15-robot grid snapshot changes the interaction
    layers' output by >= 10 % of its norm at initialisation (DESIGN.md §6), whether the
    encoder's BatchNorm runs on running statistics (eval) or on the batch's (training)."""
    from mrpp_agents.evaluation.diagnostics import neighbour_signal

    torch.manual_seed(0)
    net = PolicyNet(name, hops=hops, **opts)
    for batch_statistics in (False, True):
        ratios = [neighbour_signal(net, t, batch_statistics) for t in grid_teams]
        assert min(ratios) >= 0.1, (batch_statistics, ratios)


def test_the_first_release_init_was_deaf(grid_teams):
    """The measurement can fail: GeoGNN with torch's init and ``c = r_com`` (the first
    release) starts ~100x below the other GNNs."""
    from mrpp_agents.evaluation.diagnostics import neighbour_signal

    torch.manual_seed(0)
    net = PolicyNet("geognn", hops=2, init="torch", cutoff_scale=1.0)
    assert max(neighbour_signal(net, t) for t in grid_teams) < 0.05


def test_scaled_init_has_no_constant_offset():
    """With zero biases (and g-GNN's beta at 0) GraphSAGE and g-GNN are positively
    homogeneous at init, so no constant offset swamps a small neighbour term; a GeoGNN
    robot without neighbours keeps h' = h (ssp(0) = 0). (MAGAT's softmax is not
    homogeneous in h by construction.)"""
    rng = np.random.default_rng(2)
    maps, ei, ea = make_batch([5, 4], 6.0, rng)
    h = torch.randn(maps.shape[0], 128)
    for name, opts in SIGNAL_VARIANTS:
        torch.manual_seed(1)
        net = PolicyNet(name, hops=2, **opts)
        with torch.no_grad():
            if name == "geognn":
                torch.testing.assert_close(net.interact(h, *no_edges()), h, rtol=0, atol=0)
            elif name != "magat":
                scaled = net.interact(3 * h, ei, ea)
                torch.testing.assert_close(scaled, 3 * net.interact(h, ei, ea))


def test_residual_option_is_shared_and_legacy_configs_rebuild_the_old_layers():
    from mrpp_agents.nn import LEGACY_LAYER_OPTIONS

    for name in GNNS:
        assert PolicyNet(name, hops=1).layers[0].residual is True
        assert PolicyNet(name, hops=1, residual=False).layers[0].residual is False
        old = PolicyNet(name, hops=1).config()
        for key in ("residual", "init", "cutoff_scale"):
            old.pop(key, None)
        rebuilt = PolicyNet.from_config(old)
        for key, value in LEGACY_LAYER_OPTIONS[name].items():
            assert rebuilt.layer_options[key] == value
    with pytest.raises(ValueError, match="init"):
        PolicyNet("graphsage", init="xavier")
    with pytest.raises(ValueError, match="cutoff_scale"):
        PolicyNet("geognn", cutoff_scale=0.5)


# -- using a neighbour's view ---------------------------------------------------------------


@pytest.mark.parametrize(("name", "opts"), [("cnn", {}), *SIGNAL_VARIANTS])
def test_learns_from_a_neighbours_view(name, opts):
    """400 Adam steps on fresh batches of 32 teams: every GNN reads the informant's mark
    (>= 95 % on held-out teams; measured >= 0.969 for every variant over 5 seeds), while
    the CNN, which cannot hear it, stays at chance. A network whose messages carried
    nothing would fail. (At 200 steps the first release's deaf GeoGNN init reached only
    0.66-0.91; the ratio test above is the one that tells deaf from hearing at init.)"""
    torch.manual_seed(0)
    net = PolicyNet(name, hops=1, map_size=TINY_MAP, r_com=R_COM, **opts)
    optimizer = torch.optim.Adam(net.parameters(), lr=3e-3)
    for step in range(400):
        maps, ei, ea, labels, receivers = informant_task(32, seed=1000 + step)
        net.train()
        optimizer.zero_grad()
        logits = net(maps, ei, ea)[receivers]
        torch.nn.functional.cross_entropy(logits, labels[receivers]).backward()
        optimizer.step()
    maps, ei, ea, labels, receivers = informant_task(128, seed=1)
    net.eval()
    with torch.no_grad():
        accuracy = (net(maps, ei, ea).argmax(1)[receivers] == labels[receivers]).float().mean()
    if name == "cnn":
        assert accuracy <= 0.4
    else:
        assert accuracy >= 0.95
