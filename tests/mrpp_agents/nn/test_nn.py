"""Tests of :mod:`mrpp_agents.nn`: shapes, equivariance, decentralised execution,
bases against scipy, config round trip (what the networks learn and hear:
test_learning.py)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")
scipy_special = pytest.importorskip("scipy.special")
from nn_support import GNNS, R_COM, SMALL_MAP, build, make_batch, no_edges  # noqa: E402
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


def test_encoder_channels_option_round_trips_and_old_configs_get_the_papers():
    from mrpp_agents.nn import PAPER_ENCODER_CHANNELS

    paper = PolicyNet("geognn", hops=1)
    assert paper.encoder.channels == PAPER_ENCODER_CHANNELS == (32, 64, 128)
    small = PolicyNet("geognn", hops=1, encoder_channels=(16, 32, 64))
    cfg = json.loads(json.dumps(small.config()))
    assert cfg["encoder_channels"] == [16, 32, 64]
    twin = PolicyNet.from_config(cfg)
    assert twin.encoder.channels == (16, 32, 64)
    assert {k: v.shape for k, v in twin.state_dict().items()} == {
        k: v.shape for k, v in small.state_dict().items()
    }
    n_small = sum(p.numel() for p in small.encoder.parameters())
    assert n_small < sum(p.numel() for p in paper.encoder.parameters()) / 2
    old = paper.config()
    del old["encoder_channels"]  # a config written before the option existed
    assert PolicyNet.from_config(old).encoder.channels == PAPER_ENCODER_CHANNELS
    with pytest.raises(ValueError, match="channels"):
        PolicyNet("cnn", encoder_channels=(16, 32))


def test_in_channels_option_for_the_trail_channel():
    """4 map channels (``EnvConfig.trail_length > 0``): built, checked, recorded only when
    not 3 (old configs and default configs are unchanged and rebuild 3)."""
    import torch

    net = PolicyNet("geognn", hops=1, features=16, map_size=SMALL_MAP, in_channels=4)
    maps = torch.rand(3, 4, SMALL_MAP, SMALL_MAP)
    edge_index, edge_attr = no_edges()
    assert net(maps, edge_index, edge_attr).shape == (3, 9)
    cfg = json.loads(json.dumps(net.config()))
    assert cfg["in_channels"] == 4
    assert PolicyNet.from_config(cfg).encoder.convs[0].in_channels == 4
    assert "in_channels" not in PolicyNet("cnn").config()  # the paper's 3: not recorded
    assert PolicyNet.from_config(PolicyNet("cnn").config()).in_channels == 3
    with pytest.raises(ValueError, match=r"local_map must have shape \(n, 4, 16, 16\)"):
        net(maps[:, :3], edge_index, edge_attr)
    with pytest.raises(ValueError, match=r"local_map must have shape \(n, 3, 16, 16\)"):
        PolicyNet("cnn", map_size=SMALL_MAP)(maps, edge_index, edge_attr)
    with pytest.raises(ValueError, match="in_channels must be a positive int"):
        PolicyNet("cnn", in_channels=0)
