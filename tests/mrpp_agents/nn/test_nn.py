"""Tests of :mod:`mrpp_agents.nn`: shapes, equivariance, decentralised execution,
bases against scipy, learning, config round trip."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")
scipy_special = pytest.importorskip("scipy.special")
from scipy.integrate import quad  # noqa: E402

from mrpp_agents.nn import (  # noqa: E402
    NETWORKS,
    BesselBasis,
    Envelope,
    GaussianBasis,
    GeoGNNLayer,
    MAGATLayer,
    PolicyNet,
    SphericalBasis,
    scatter_mean,
    segment_softmax,
    spherical_jn,
    spherical_jn_zeros,
    ssp,
)
from mrpp_env.graph import communication_graph  # noqa: E402

GNNS = tuple(n for n in NETWORKS if n != "cnn")
R_COM = 5.0
SMALL_MAP = 16  # a small local map keeps the CNN cheap where the map size is irrelevant


# -- helpers ------------------------------------------------------------------------------


def make_graph(n: int, side: float, rng: np.random.Generator):
    """Random team of ``n`` robots in a ``side`` x ``side`` box, graph as the env builds it."""
    pos = rng.uniform(0.0, side, size=(n, 2))
    g = communication_graph(pos, np.ones(n, bool), R_COM, [f"r{i}" for i in range(n)])
    return torch.from_numpy(g.edge_index), torch.from_numpy(g.edge_attr)


def make_batch(sizes, side: float, rng: np.random.Generator, map_size: int = SMALL_MAP):
    """Flat disjoint union of teams with random maps."""
    eis, eas, offset = [], [], 0
    for n in sizes:
        ei, ea = make_graph(n, side, rng)
        eis.append(ei + offset)
        eas.append(ea)
        offset += n
    maps = torch.from_numpy((rng.random((offset, 3, map_size, map_size)) < 0.1).astype(np.float32))
    return maps, torch.cat(eis, 1), torch.cat(eas, 0)


def build(name: str, hops: int = 2, map_size: int = SMALL_MAP, seed: int = 0, **opts):
    torch.manual_seed(seed)
    return PolicyNet(name, hops=hops, map_size=map_size, r_com=R_COM, **opts).eval()


def no_edges():
    return torch.zeros(2, 0, dtype=torch.long), torch.zeros(0, 2)


# -- shapes, dtypes, edge cases -----------------------------------------------------------


@pytest.mark.parametrize("name", NETWORKS)
@pytest.mark.parametrize("hops", [1, 2, 3])
def test_shapes_and_dtypes(name, hops):
    rng = np.random.default_rng(hops)
    net = build(name, hops, map_size=40)
    cases = {
        "30 robots": make_batch([30], 12.0, rng, 40),
        "single": (torch.rand(1, 3, 40, 40), *no_edges()),
        "isolated": (torch.rand(4, 3, 40, 40), *no_edges()),
    }
    maps, ei, _ = cases["30 robots"]
    assert ei.shape[1] > 30  # a connected-ish team
    with torch.no_grad():
        for label, (maps, ei, ea) in cases.items():
            out = net(maps, ei, ea)
            assert out.shape == (maps.shape[0], 9), label
            assert out.dtype == torch.float32, label
            assert torch.isfinite(out).all(), label
            h = net.encode(maps)
            assert h.shape == (maps.shape[0], 128)
            assert net.interact(h, ei, ea).shape == h.shape
            assert net.decide(h).shape == (maps.shape[0], 9)


@pytest.mark.parametrize("name", NETWORKS)
def test_isolated_robot_ignores_others_and_trains(name):
    """An isolated robot's logits do not depend on the rest of the team; gradients are
    finite in training mode with isolated robots present."""
    rng = np.random.default_rng(1)
    net = build(name, 2)
    maps, ei, ea = make_batch([6], 6.0, rng)
    lone = torch.rand(1, 3, SMALL_MAP, SMALL_MAP)
    with torch.no_grad():
        alone = net(lone, *no_edges())
        together = net(torch.cat([maps, lone]), ei, ea)[-1:]
    torch.testing.assert_close(together, alone, atol=1e-5, rtol=0)
    net.train()
    loss = net(torch.cat([maps, lone]), ei, ea).logsumexp(1).sum()
    loss.backward()
    assert all(torch.isfinite(p.grad).all() for p in net.parameters() if p.grad is not None)


def test_bad_arguments():
    with pytest.raises(ValueError, match="name"):
        PolicyNet("gcn")
    for hops in (0, 4, -1, True, 2.5):
        with pytest.raises(ValueError, match=rf"hops.*{hops!r}"):
            PolicyNet("geognn", hops=hops)
    assert PolicyNet("cnn", hops=3).hops == 0  # documented: ignored for the CNN
    with pytest.raises(ValueError, match="edge_basis"):
        PolicyNet("geognn", edge_basis="dime")
    with pytest.raises(ValueError, match="angular_basis"):
        PolicyNet("geognn", angular_basis="spherical")
    with pytest.raises(ValueError, match="heads"):
        PolicyNet("graphsage", heads=2)
    with pytest.raises(ValueError, match="heads"):
        MAGATLayer(128, heads=3)
    net = PolicyNet("graphsage", map_size=SMALL_MAP)
    with pytest.raises(ValueError, match="edge_attr"):
        net(torch.rand(2, 3, SMALL_MAP, SMALL_MAP), torch.tensor([[0], [1]]), torch.zeros(2, 2))


# -- permutation equivariance and decentralised execution ---------------------------------


@pytest.mark.parametrize("name", NETWORKS)
@pytest.mark.parametrize("hops", [1, 3])
def test_permutation_equivariance(name, hops):
    rng = np.random.default_rng(7)
    net = build(name, hops)
    maps, ei, ea = make_batch([9, 7], 7.0, rng)
    n = maps.shape[0]
    perm = torch.randperm(n, generator=torch.Generator().manual_seed(3))
    inv = torch.argsort(perm)  # new index of old node k is inv[k]
    eperm = torch.randperm(ei.shape[1], generator=torch.Generator().manual_seed(4))
    with torch.no_grad():
        out = net(maps, ei, ea)
        out_p = net(maps[perm], inv[ei][:, eperm], ea[eperm])
    torch.testing.assert_close(out_p, out[perm], atol=1e-5, rtol=0)


@pytest.mark.parametrize("name", NETWORKS)
@pytest.mark.parametrize("hops", [1, 2, 3])
def test_decentralised_equals_batched(name, hops):
    rng = np.random.default_rng(11 + hops)
    net = build(name, hops)
    maps, ei, ea = make_batch([10, 1, 5], 8.0, rng)
    with torch.no_grad():
        torch.testing.assert_close(
            net.decentralised_forward(maps, ei, ea), net(maps, ei, ea), atol=1e-5, rtol=0
        )


def test_receptive_field_is_hops():
    """On a path 0-1-2-3, robot 0 hears of robot 3 only with 3 hops (bit-exactly
    unaffected with 2). float64, since at initialisation each hop attenuates the
    neighbours' signal (default init), and a 3-hop change can vanish in float32."""
    ei = torch.tensor([[1, 0, 2, 1, 3, 2], [0, 1, 1, 2, 2, 3]])
    ea = torch.tensor([[4.0, 0.0], [4.0, math.pi]] * 3, dtype=torch.float64)
    h = torch.randn(4, 128, dtype=torch.float64)
    h2 = h.clone()
    h2[3] = torch.randn(128, dtype=torch.float64)
    for name in GNNS:
        for hops in (2, 3):
            net = build(name, hops).double()
            with torch.no_grad():
                changed = not torch.equal(net.interact(h, ei, ea)[0], net.interact(h2, ei, ea)[0])
            assert changed == (hops == 3), (name, hops)


# -- bases against scipy -------------------------------------------------------------------


def test_spherical_jn_matches_scipy_and_is_smooth_at_zero():
    x = np.concatenate([[0.0, 1e-12, 1e-6, 1e-3], np.linspace(0.0, 40.0, 4001)])
    xt = torch.tensor(x, dtype=torch.float64, requires_grad=True)
    for l in range(9):
        np.testing.assert_allclose(
            spherical_jn(l, xt).detach().numpy(), scipy_special.spherical_jn(l, x), atol=1e-12
        )
        (grad,) = torch.autograd.grad(spherical_jn(l, xt).sum(), xt)
        np.testing.assert_allclose(
            grad.numpy(), scipy_special.spherical_jn(l, x, derivative=True), atol=1e-10
        )


def test_roots():
    z = spherical_jn_zeros(7, 6)
    assert z.shape == (7, 6)
    np.testing.assert_allclose(z[0], np.arange(1, 7) * np.pi, rtol=1e-15)
    for l in range(7):
        assert np.abs(scipy_special.spherical_jn(l, z[l])).max() < 1e-8
        assert np.all(np.diff(z[l]) > 0)
    # interlacing: z_{l-1,n} < z_{l,n} < z_{l-1,n+1}
    assert np.all(z[:-1] < z[1:])
    assert np.all(z[1:, :-1] < z[:-1, 1:])


@pytest.mark.parametrize("envelope", [None, 6])
def test_bbf_matches_scipy(envelope):
    c = R_COM
    r = np.random.default_rng(0).uniform(0.0, c, 200)
    basis = BesselBasis(6, c, envelope).double()
    got = basis(torch.tensor(r)).numpy()
    n = np.arange(1, 7)
    # sqrt(2/c) sin(n pi r / c) / r == sqrt(2/c) (n pi / c) j_0(n pi r / c)
    want = (
        np.sqrt(2 / c) * n * np.pi / c * scipy_special.spherical_jn(0, np.outer(r, n) * np.pi / c)
    )
    np.testing.assert_allclose(
        want, np.sqrt(2 / c) * np.sin(np.outer(r, n) * np.pi / c) / r[:, None]
    )
    if envelope is not None:
        x = r / c
        p = envelope
        u = (
            1
            - (p + 1) * (p + 2) / 2 * x**p
            + p * (p + 2) * x ** (p + 1)
            - p * (p + 1) / 2 * x ** (p + 2)
        )
        want = want * u[:, None]
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
    # float32 as used in the network
    got32 = BesselBasis(6, c, envelope)(torch.tensor(r, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(got32, want, atol=1e-5)


def test_envelope_is_a_smooth_cutoff():
    x = torch.tensor([0.0, 0.5, 1.0, 1.5], dtype=torch.float64, requires_grad=True)
    u = Envelope(6)(x)
    assert u[0].item() == pytest.approx(1.0) and u[2].item() == pytest.approx(0.0, abs=1e-12)
    (du,) = torch.autograd.grad(u.sum(), x)
    assert du[2].item() == pytest.approx(0.0, abs=1e-10) and u[3].item() == 0.0


@pytest.mark.parametrize("angular", ["legendre", "fourier"])
def test_sbf_matches_scipy(angular):
    c, L, N = R_COM, 7, 6
    rng = np.random.default_rng(1)
    r, th = rng.uniform(0.0, c, 300), rng.uniform(-np.pi, np.pi, 300)
    basis = SphericalBasis(L, N, c, angular)
    z = spherical_jn_zeros(L, N)
    norm = np.sqrt(2 / (c**3 * scipy_special.spherical_jn(np.arange(1, L + 1)[:, None], z) ** 2))
    np.testing.assert_allclose(basis.norm, norm)
    rad = norm * scipy_special.spherical_jn(
        np.arange(L)[None, :, None], z[None] * r[:, None, None] / c
    )  # (E, L, N)
    if angular == "legendre":
        ang = np.stack(
            [
                np.sqrt((2 * l + 1) / (4 * np.pi)) * scipy_special.eval_legendre(l, np.cos(th))
                for l in range(L)
            ],
            axis=1,
        )
    else:
        cols = [np.full_like(th, 1 / np.sqrt(2 * np.pi))]
        for m in range(1, L // 2 + 1):
            cols += [np.cos(m * th) / np.sqrt(np.pi), np.sin(m * th) / np.sqrt(np.pi)]
        ang = np.stack(cols[:L], axis=1)
    want = (rad * ang[:, :, None]).reshape(len(r), L * N)
    got64 = basis.double()(torch.tensor(r), torch.tensor(th)).numpy()
    np.testing.assert_allclose(got64, want, atol=1e-6)  # buffers hold float32 roots
    got32 = SphericalBasis(L, N, c, angular)(
        torch.tensor(r, dtype=torch.float32), torch.tensor(th, dtype=torch.float32)
    ).numpy()
    np.testing.assert_allclose(got32, want, atol=2e-5)


def test_sbf_radial_normalisation():
    c, L, N = R_COM, 7, 6
    basis = SphericalBasis(L, N, c)
    for l in range(L):
        for n in range(N):
            z, nrm = basis.roots[l, n], basis.norm[l, n]
            val, _ = quad(
                lambda r, l=l, z=z, nrm=nrm: (
                    (nrm * scipy_special.spherical_jn(l, z * r / c)) ** 2 * r**2
                ),
                0.0,
                c,
                limit=200,
            )
            assert val == pytest.approx(1.0, abs=1e-4), (l, n)


def test_fourier_harmonics_are_orthonormal():
    th = torch.linspace(-math.pi, math.pi, 20001, dtype=torch.float64)[:-1]
    for angular in ("fourier",):
        a = SphericalBasis(7, 1, angular=angular).angular_part(th)
        gram = a.T @ a * (2 * math.pi / len(th))
        torch.testing.assert_close(gram, torch.eye(7, dtype=torch.float64), atol=1e-9, rtol=0)


def test_gaussian_basis():
    r = torch.tensor([0.0, 5.0 * 10 / 49, 5.0, 2.5])
    out = GaussianBasis(50, 5.0)(r)
    assert out.shape == (4, 50)
    torch.testing.assert_close(out.max(1).values[:3], torch.ones(3))  # on a centre
    delta = 5.0 / 49
    assert out[3, 24].item() == pytest.approx(math.exp(-0.5 * (2.5 - 24 * delta) ** 2 / delta**2))


# -- left / right: fourier vs legendre -------------------------------------------------------


@pytest.mark.parametrize("angular", ["legendre", "fourier"])
def test_mirrored_neighbour_layouts(angular):
    """Neighbour at bearing theta vs -theta: the paper's Legendre basis (cos theta only)
    gives identical outputs, the signed Fourier basis different ones."""
    net = build("geognn", 2, angular_basis=angular)
    maps = torch.rand(2, 3, SMALL_MAP, SMALL_MAP)
    ei = torch.tensor([[1, 0], [0, 1]])
    theta, r = 0.7, 3.0

    def layout(t):
        back = math.atan2(-math.sin(t), -math.cos(t))  # robot 0 seen from robot 1
        return torch.tensor([[r, t], [r, back]], dtype=torch.float32)

    layer = net.layers[0]
    h = torch.randn(2, 128)
    with torch.no_grad():
        left, right = net(maps, ei, layout(theta)), net(maps, ei, layout(-theta))
        h_left, h_right = layer(h, ei, layout(theta)), layer(h, ei, layout(-theta))
    if angular == "legendre":
        torch.testing.assert_close(left, right, atol=1e-7, rtol=0)
        torch.testing.assert_close(h_left, h_right, atol=1e-6, rtol=0)
    else:
        assert (left - right).abs().max() > 1e-5  # logits ~0.1, float32 noise ~1e-8
        assert (h_left - h_right).abs().max() > 1e-2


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


# -- bookkeeping ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", NETWORKS)
def test_config_round_trip(name):
    rng = np.random.default_rng(9)
    opts = {"heads": 4, "bottleneck": 32} if name == "magat" else {}
    net = build(name, 3, **opts)
    cfg = json.loads(json.dumps(net.config()))
    assert cfg["name"] == name and cfg["hops"] == (0 if name == "cnn" else 3)
    torch.manual_seed(123)  # different init, then overwritten by the state dict
    twin = PolicyNet.from_config(cfg)
    twin.load_state_dict(net.state_dict())
    twin.eval()
    maps, ei, ea = make_batch([6, 4], 6.0, rng)
    with torch.no_grad():
        torch.testing.assert_close(twin(maps, ei, ea), net(maps, ei, ea), atol=0, rtol=0)
    assert twin.config() == net.config()


def test_message_bytes_and_parameters():
    for name in NETWORKS:
        for hops in (1, 2, 3):
            net = PolicyNet(name, hops=hops, map_size=SMALL_MAP)
            want = 0 if name == "cnn" else hops * 128 * 4
            assert net.message_bytes_per_step() == want
    small = {"map_size": SMALL_MAP}
    assert PolicyNet("magat", bottleneck=16, **small).message_bytes_per_step() == 2 * 16 * 4
    counts = {name: PolicyNet(name, hops=2, **small).num_parameters() for name in NETWORKS}
    assert counts["cnn"] < min(counts[n] for n in GNNS)
    # hops=2 GeoGNN: 2 x (3 Linear(F, F) + bias-free Linear(6, F) and Linear(42, F))
    assert counts["geognn"] - counts["cnn"] == 2 * (3 * (128 * 128 + 128) + 128 * (6 + 42))
    sizes = [
        PolicyNet("geognn", edge_basis=b, **small).num_parameters()
        for b in ("none", "rbf", "bbf-sbf")
    ]
    assert sizes[0] < sizes[1] and sizes[0] < sizes[2]


def test_reset_parameters_and_seeding():
    a, b = build("geognn", 2, seed=0), build("geognn", 2, seed=0)
    for pa, pb in zip(a.state_dict().values(), b.state_dict().values()):
        assert torch.equal(pa, pb)
    before = a.layers[0].lin_in.weight.clone()
    a.reset_parameters()
    assert not torch.equal(before, a.layers[0].lin_in.weight)


def test_ops():
    assert ssp(torch.zeros(1)).item() == 0.0
    torch.testing.assert_close(
        ssp(torch.tensor([3.0])), torch.log(0.5 * torch.exp(torch.tensor([3.0])) + 0.5)
    )
    index = torch.tensor([0, 0, 2, 2, 2])
    alpha = segment_softmax(torch.randn(5, 3) * 50, index, 4)
    torch.testing.assert_close(
        scatter_mean(alpha, index, 4) * torch.tensor([[2.0], [1], [3], [1]]),
        torch.tensor([[1.0] * 3, [0] * 3, [1] * 3, [0] * 3]),
    )


def test_geognn_ablations_run():
    rng = np.random.default_rng(2)
    h = torch.randn(10, 128)
    _, ei, ea = make_batch([10], 6.0, rng)
    for basis in ("none", "rbf", "bbf-sbf"):
        layer = GeoGNNLayer(128, R_COM, edge_basis=basis, envelope_exponent=6)
        out = layer(h, ei, ea)
        assert out.shape == h.shape and torch.isfinite(out).all()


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

TINY_MAP = 8


def informant_task(teams: int, seed: int):
    """Teams of 3: a receiver (node 3t), an informant (3t + 1) and a distractor (3t + 2),
    the receiver linked both ways to the other two at random (r, theta) (area-uniform
    r < 4.9 m). Every map holds sparse random obstacle cells (channel 0); only the
    informant's map holds a 2x2 mark in the goal channel, in one of 4 quadrants q. The
    receiver's label is action 2q (east, north, west, south): a function of a
    neighbour's map only, so a network that ignores its messages is at chance (1/4).

    Returns maps (3T, 3, 8, 8), edge_index, edge_attr, labels (3T,), receivers (T,)."""
    rng = np.random.default_rng(seed)
    n = 3 * teams
    maps = (rng.random((n, 3, TINY_MAP, TINY_MAP)) < 0.05).astype(np.float32)
    maps[:, 2] = 0.0
    quadrant = rng.integers(0, 4, teams)
    half = TINY_MAP // 2
    src, dst, attr = [], [], []
    for t in range(teams):
        row = (quadrant[t] // 2) * half + rng.integers(0, half - 1)
        col = (quadrant[t] % 2) * half + rng.integers(0, half - 1)
        maps[3 * t + 1, 2, row : row + 2, col : col + 2] = 1.0
        for other in (3 * t + 1, 3 * t + 2):
            r = 4.9 * math.sqrt(rng.uniform(0.01, 1.0))
            theta = rng.uniform(-math.pi, math.pi)
            back = math.atan2(-math.sin(theta), -math.cos(theta))
            src += [other, 3 * t]
            dst += [3 * t, other]
            attr += [(r, theta), (r, back)]
    labels = np.full(n, 8)
    labels[0::3] = 2 * quadrant
    return (
        torch.from_numpy(maps),
        torch.tensor([src, dst]),
        torch.tensor(attr, dtype=torch.float32),
        torch.from_numpy(labels),
        torch.arange(0, n, 3),
    )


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
