r"""Geometric edge bases of GeoGNN: Bessel (BBF), spherical-Bessel (SBF), Gaussian (RBF).

Every basis maps the attributes of an edge ``j -> i`` -- the distance ``r_ij`` in metres
and the signed world-frame bearing ``theta_ij`` in radians (see :mod:`mrpp_env.graph`) --
to a small vector of smooth functions that a bias-free dense layer then projects to the
feature size (:class:`mrpp_agents.nn.layers.GeoGNNLayer`).

Pure torch (differentiable in ``r`` and ``theta``); scipy is used only once, at
construction, to find the roots ``z_ln`` of the spherical Bessel functions.

Pieces
    :func:`spherical_jn`  -- ``j_l(x)`` in torch, stable at ``x -> 0``.
    :func:`spherical_jn_zeros` -- the roots ``z_ln`` (scipy ``spherical_jn`` + ``brentq``).
    :func:`legendre` -- ``P_l(x)`` in torch.
    :class:`Envelope` -- DimeNet's smooth polynomial cutoff (optional, off by default).
    :class:`BesselBasis` -- ``BBF_n(r)``.
    :class:`SphericalBasis` -- ``SBF_ln(r, theta)`` with the paper's Legendre angular
    part or our signed Fourier one.
    :class:`GaussianBasis` -- SchNet's Gaussian radial basis (the ``"rbf"`` ablation).

Numerics: ``j_l`` is evaluated by its power series for ``x < l + 1`` and by upward
recurrence from ``j_0 = sin x / x`` and ``j_1`` above; both branches are guarded so that
neither the value nor the gradient is ever NaN/inf (``x = 0`` included). In float32 the
bases agree with scipy to ~1e-6 absolute; pass float64 inputs for ~1e-12.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from scipy.optimize import brentq
from scipy.special import spherical_jn as _scipy_jn
from torch import Tensor, nn

__all__ = [
    "ANGULAR_BASES",
    "BesselBasis",
    "Envelope",
    "GaussianBasis",
    "SphericalBasis",
    "fourier_harmonics",
    "legendre",
    "spherical_jn",
    "spherical_jn_zeros",
]

ANGULAR_BASES = ("legendre", "fourier")

_SERIES_TERMS = 30  # power-series terms for j_l at x < l + 1 (converges far below 1e-16)


def spherical_jn(l: int, x: Tensor) -> Tensor:
    r"""Spherical Bessel function of the first kind, :math:`j_l(x)`, in torch.

    .. math::
        j_0(x) = \frac{\sin x}{x}, \quad
        j_1(x) = \frac{\sin x}{x^2} - \frac{\cos x}{x}, \quad
        j_{l+1}(x) = \frac{2l+1}{x} j_l(x) - j_{l-1}(x)

    and, for :math:`x < l + 1` where the upward recurrence loses digits,

    .. math::
        j_l(x) = \frac{x^l}{(2l+1)!!} \sum_{k \ge 0}
        \frac{(-x^2/2)^k}{k!\,(2l+3)(2l+5)\cdots(2l+2k+1)}

    Differentiable everywhere on :math:`x \ge 0` (finite value and gradient at 0).

    Args:
        l (int): order, ``l >= 0``.
        x (Tensor): arguments, ``x >= 0``.

    Shapes:
        - **input:** any shape
        - **output:** same shape and dtype as ``x``
    """
    if l < 0:
        raise ValueError(f"l must be >= 0, got {l}")
    if l == 0:
        return torch.sinc(x / math.pi)
    use_series = x < l + 1.0
    # Double-where guards: each branch only ever sees arguments where it is finite.
    xs = torch.where(use_series, x, torch.zeros_like(x))
    xr = torch.where(use_series, torch.full_like(x, l + 1.0), x)

    # Power series around 0.
    lead = xs**l / float(np.prod(np.arange(1, 2 * l + 2, 2, dtype=np.float64)))
    term = torch.ones_like(xs)
    total = torch.ones_like(xs)
    half_x2 = -0.5 * xs * xs
    for k in range(1, _SERIES_TERMS):
        term = term * half_x2 / (k * (2 * l + 2 * k + 1))
        total = total + term
    series = lead * total

    # Upward recurrence (stable for x > l).
    s, c = torch.sin(xr), torch.cos(xr)
    j_prev = s / xr
    j_cur = s / (xr * xr) - c / xr
    for m in range(1, l):
        j_prev, j_cur = j_cur, (2 * m + 1) / xr * j_cur - j_prev
    return torch.where(use_series, series, j_cur)


def spherical_jn_zeros(num_spherical: int, num_radial: int) -> np.ndarray:
    r"""The first ``num_radial`` positive roots :math:`z_{ln}` of :math:`j_l`,
    ``l = 0 .. num_spherical - 1``.

    The roots of :math:`j_0` are :math:`n\pi`; those of :math:`j_l` interlace those of
    :math:`j_{l-1}` (exactly one root of :math:`j_l` between two consecutive roots of
    :math:`j_{l-1}`), so each is bracketed and found with :func:`scipy.optimize.brentq`.

    Args:
        num_spherical (int): number of orders ``L``.
        num_radial (int): roots per order ``N``.

    Returns:
        (L, N) float64 array, row ``l`` increasing.
    """
    if num_spherical < 1 or num_radial < 1:
        raise ValueError(
            f"num_spherical and num_radial must be >= 1, got {num_spherical}, {num_radial}"
        )
    count = num_radial + num_spherical - 1  # order l needs count - l roots below
    roots = np.arange(1, count + 1, dtype=np.float64) * np.pi
    out = np.empty((num_spherical, num_radial), dtype=np.float64)
    out[0] = roots[:num_radial]
    for l in range(1, num_spherical):
        roots = np.array(
            [
                brentq(lambda x, l=l: _scipy_jn(l, x), roots[k], roots[k + 1], xtol=1e-15)
                for k in range(len(roots) - 1)
            ]
        )
        out[l] = roots[:num_radial]
    return out


def legendre(l: int, x: Tensor) -> Tensor:
    r"""Legendre polynomial :math:`P_l(x)` by Bonnet's recurrence
    :math:`(k+1) P_{k+1} = (2k+1) x P_k - k P_{k-1}`.

    Shapes:
        - **input:** any shape
        - **output:** same shape as ``x``
    """
    p_prev, p_cur = torch.ones_like(x), x
    if l == 0:
        return p_prev
    for k in range(1, l):
        p_prev, p_cur = p_cur, ((2 * k + 1) * x * p_cur - k * p_prev) / (k + 1)
    return p_cur


def fourier_harmonics(num: int, theta: Tensor) -> Tensor:
    r"""The first ``num`` orthonormal circular harmonics on :math:`[-\pi, \pi)`:

    .. math::
        \frac{1}{\sqrt{2\pi}},\ \frac{\cos\theta}{\sqrt\pi},\ \frac{\sin\theta}{\sqrt\pi},\
        \frac{\cos 2\theta}{\sqrt\pi},\ \frac{\sin 2\theta}{\sqrt\pi},\ \ldots

    i.e. ``m = 1 .. floor(num / 2)`` (for even ``num`` the last ``sin`` is dropped).

    Shapes:
        - **input:** ``theta`` (E,) radians
        - **output:** (E, num)
    """
    out = [torch.full_like(theta, 1.0 / math.sqrt(2.0 * math.pi))]
    m = 1
    while len(out) < num:
        out.append(torch.cos(m * theta) / math.sqrt(math.pi))
        if len(out) < num:
            out.append(torch.sin(m * theta) / math.sqrt(math.pi))
        m += 1
    return torch.stack(out, dim=-1)


class Envelope(nn.Module):
    r"""DimeNet's polynomial envelope, a smooth cutoff of the radial bases:

    .. math::
        u(x) = 1 - \frac{(p+1)(p+2)}{2} x^p + p(p+2) x^{p+1} - \frac{p(p+1)}{2} x^{p+2},
        \qquad x = r / c,

    with :math:`u(0) = 1` and :math:`u(1) = u'(1) = u''(1) = 0`; zero for :math:`x \ge 1`.
    (DimeNet multiplies it with :math:`\sin(n\pi x)` in place of the :math:`1/x`
    factor; here it multiplies the paper's normalised bases, which keep their
    :math:`1/r`.)

    Args:
        exponent (int): :math:`p \ge 1` (DimeNet: 6, i.e. ``envelope_exponent=5`` + 1).

    Shapes:
        - **input:** ``x`` any shape (dimensionless ``r / c``)
        - **output:** same shape
    """

    def __init__(self, exponent: int) -> None:
        super().__init__()
        if int(exponent) != exponent or exponent < 1:
            raise ValueError(f"envelope exponent must be an int >= 1, got {exponent!r}")
        self.p = int(exponent)

    def forward(self, x: Tensor) -> Tensor:
        p = self.p
        a, b, c = -(p + 1) * (p + 2) / 2, p * (p + 2), -p * (p + 1) / 2
        xp = x.pow(p)
        u = 1.0 + a * xp + b * xp * x + c * xp * x * x
        return torch.where(x < 1.0, u, torch.zeros_like(u))

    def extra_repr(self) -> str:
        return f"exponent={self.p}"


class BesselBasis(nn.Module):
    r"""Radial Bessel basis of DimeNet / the paper's :math:`BBF_n`:

    .. math::
        BBF_n(r) = \sqrt{\frac{2}{c}} \frac{\sin(n \pi r / c)}{r}, \qquad n = 1..N,

    orthonormal on :math:`[0, c]` with weight :math:`r^2`; its limit
    :math:`\sqrt{2/c}\, n\pi / c` is used at :math:`r = 0`. Optionally multiplied by
    the :class:`Envelope` :math:`u(r/c)` (off by default, as in the paper).

    Args:
        num_radial (int): :math:`N`. (default: :obj:`6`)
        cutoff (float): :math:`c` in metres (GeoGNN: :math:`r_{COM}`). (default: :obj:`5.0`)
        envelope_exponent (int, optional): :math:`p` of :class:`Envelope`; :obj:`None`
            for none. (default: :obj:`None`)

    Shapes:
        - **input:** ``r`` (E,) metres
        - **output:** (E, N)
    """

    def __init__(
        self, num_radial: int = 6, cutoff: float = 5.0, envelope_exponent: int | None = None
    ) -> None:
        super().__init__()
        if num_radial < 1:
            raise ValueError(f"num_radial must be >= 1, got {num_radial}")
        if not cutoff > 0:
            raise ValueError(f"cutoff must be > 0, got {cutoff}")
        self.num_radial = int(num_radial)
        self.cutoff = float(cutoff)
        self.envelope = None if envelope_exponent is None else Envelope(envelope_exponent)

    def reset_parameters(self) -> None:
        """No learnable parameters."""

    def forward(self, r: Tensor) -> Tensor:
        n = torch.arange(1, self.num_radial + 1, dtype=r.dtype, device=r.device)
        freq = n * (math.pi / self.cutoff)
        x = r.unsqueeze(-1) * freq  # (E, N) = n pi r / c
        # sin(w r) / r = w * sinc(w r / pi): exact and smooth at r = 0.
        out = math.sqrt(2.0 / self.cutoff) * freq * torch.sinc(x / math.pi)
        if self.envelope is not None:
            out = out * self.envelope(r / self.cutoff).unsqueeze(-1)
        return out

    def extra_repr(self) -> str:
        return f"num_radial={self.num_radial}, cutoff={self.cutoff}"


class SphericalBasis(nn.Module):
    r"""Spherical Bessel basis of DimeNet / the paper's :math:`SBF_{ln}`, in 2D:

    .. math::
        SBF_{ln}(r, \theta) = N_{ln}\, j_l\!\left(\frac{z_{ln}}{c} r\right) A_l(\theta),
        \qquad N_{ln} = \sqrt{\frac{2}{c^3\, j_{l+1}(z_{ln})^2}},

    ``l = 0..L-1``, ``n = 1..N``, :math:`z_{ln}` the :math:`n`-th positive root of
    :math:`j_l` (:func:`spherical_jn_zeros`). :math:`N_{ln}` makes each radial function
    unit-norm on :math:`[0, c]` with weight :math:`r^2` (the paper's typeset formula puts
    the whole product under the square root; that is a typo). The angular part
    :math:`A_l` is chosen by ``angular``:

    * ``"legendre"`` (the paper): :math:`A_l = Y_l^0(\theta) =
      \sqrt{(2l+1)/(4\pi)}\, P_l(\cos\theta)`. It depends on :math:`\cos\theta` only, so
      in 2D it **cannot tell a neighbour on the left from one on the right**
      (:math:`\theta` and :math:`-\theta` give the same features).
    * ``"fourier"`` (ours): :math:`A_l` is the :math:`l`-th signed circular harmonic
      :math:`\{1, \cos\theta, \sin\theta, \cos 2\theta, \ldots\}` (orthonormal,
      :func:`fourier_harmonics`), which does distinguish mirrored layouts. Only the
      angular factor changes; the radial part of row ``l`` stays :math:`j_l`, so the
      two choices differ in exactly one factor (a clean ablation).

    :math:`\theta` is the world-frame bearing of the neighbour (robots share a compass),
    not a DimeNet bond angle. The optional :class:`Envelope` multiplies every entry.

    Args:
        num_spherical (int): :math:`L`. (default: :obj:`7`)
        num_radial (int): :math:`N`. (default: :obj:`6`)
        cutoff (float): :math:`c` in metres. (default: :obj:`5.0`)
        angular (str): ``"legendre"`` or ``"fourier"``. (default: :obj:`"legendre"`)
        envelope_exponent (int, optional): see :class:`Envelope`. (default: :obj:`None`)

    Attributes:
        roots: (L, N) float64 numpy array of :math:`z_{ln}`.
        norm: (L, N) float64 numpy array of :math:`N_{ln}`.

    Shapes:
        - **input:** ``r`` (E,) metres, ``theta`` (E,) radians
        - **output:** (E, L * N), index ``l * N + (n - 1)``
    """

    def __init__(
        self,
        num_spherical: int = 7,
        num_radial: int = 6,
        cutoff: float = 5.0,
        angular: str = "legendre",
        envelope_exponent: int | None = None,
    ) -> None:
        super().__init__()
        if angular not in ANGULAR_BASES:
            raise ValueError(f"angular_basis must be one of {ANGULAR_BASES}, got {angular!r}")
        if not cutoff > 0:
            raise ValueError(f"cutoff must be > 0, got {cutoff}")
        self.num_spherical = int(num_spherical)
        self.num_radial = int(num_radial)
        self.cutoff = float(cutoff)
        self.angular = angular
        self.envelope = None if envelope_exponent is None else Envelope(envelope_exponent)
        self.roots = spherical_jn_zeros(num_spherical, num_radial)
        jl1 = np.stack([_scipy_jn(l + 1, self.roots[l]) for l in range(num_spherical)])
        self.norm = np.sqrt(2.0 / (cutoff**3 * jl1**2))
        # float64 constants (cast to the input's dtype in forward), not in the state dict.
        self.register_buffer("freq", torch.tensor(self.roots / cutoff), persistent=False)
        self.register_buffer("scale", torch.tensor(self.norm), persistent=False)

    def reset_parameters(self) -> None:
        """No learnable parameters."""

    def angular_part(self, theta: Tensor) -> Tensor:
        """:math:`A_l(\\theta)`, shape (E, L)."""
        if self.angular == "fourier":
            return fourier_harmonics(self.num_spherical, theta)
        cos = torch.cos(theta)
        return torch.stack(
            [
                math.sqrt((2 * l + 1) / (4 * math.pi)) * legendre(l, cos)
                for l in range(self.num_spherical)
            ],
            dim=-1,
        )

    def radial_part(self, r: Tensor) -> Tensor:
        """:math:`N_{ln} j_l(z_{ln} r / c)` (times the envelope), shape (E, L, N)."""
        freq, scale = self.freq.to(r.dtype), self.scale.to(r.dtype)
        x = r[:, None, None] * freq  # (E, L, N)
        rad = torch.stack([spherical_jn(l, x[:, l]) for l in range(self.num_spherical)], dim=1)
        rad = rad * scale
        if self.envelope is not None:
            rad = rad * self.envelope(r / self.cutoff)[:, None, None]
        return rad

    def forward(self, r: Tensor, theta: Tensor) -> Tensor:
        out = self.radial_part(r) * self.angular_part(theta).unsqueeze(-1)
        return out.reshape(r.shape[0], self.num_spherical * self.num_radial)

    def extra_repr(self) -> str:
        return (
            f"num_spherical={self.num_spherical}, num_radial={self.num_radial}, "
            f"cutoff={self.cutoff}, angular={self.angular!r}"
        )


class GaussianBasis(nn.Module):
    r"""SchNet's Gaussian radial basis (the ``edge_basis="rbf"`` ablation):

    .. math::
        \mathrm{RBF}_k(r) = \exp\!\left(-\gamma (r - \mu_k)^2\right), \qquad
        \mu_k = \mathrm{linspace}(0, c, K)_k, \quad \gamma = \frac{1}{2\,\Delta\mu^2}.

    Args:
        num_gaussians (int): :math:`K >= 2`. (default: :obj:`50`, as SchNet)
        cutoff (float): :math:`c` in metres. (default: :obj:`5.0`)

    Shapes:
        - **input:** ``r`` (E,) metres
        - **output:** (E, K)
    """

    def __init__(self, num_gaussians: int = 50, cutoff: float = 5.0) -> None:
        super().__init__()
        if num_gaussians < 2:
            raise ValueError(f"num_gaussians must be >= 2, got {num_gaussians}")
        self.num_gaussians = int(num_gaussians)
        self.cutoff = float(cutoff)
        offset = torch.linspace(0.0, cutoff, num_gaussians, dtype=torch.float64)
        self.gamma = 0.5 / float(offset[1] - offset[0]) ** 2
        self.register_buffer("offset", offset, persistent=False)

    def reset_parameters(self) -> None:
        """No learnable parameters."""

    def forward(self, r: Tensor) -> Tensor:
        d = r.unsqueeze(-1) - self.offset.to(r.dtype)
        return torch.exp(-self.gamma * d * d)

    def extra_repr(self) -> str:
        return f"num_gaussians={self.num_gaussians}, cutoff={self.cutoff}"
