r"""The GeoGNN interaction layer (the paper, Fig. 3/4): :class:`GeoGNNLayer`, a SchNet-style
block whose continuous filter is the DimeConv of the Bessel and spherical bases
(:mod:`.basis`), with its edge-basis ablations :data:`EDGE_BASES` and the unit-RMS gains
of those bases. It implements the contract of :class:`~.interaction.InteractionLayer`;
:mod:`mrpp_agents.nn` exports these names beside the other GNNs' layers.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from .basis import ANGULAR_BASES, BesselBasis, GaussianBasis, SphericalBasis
from .interaction import SSP_SLOPE, InteractionLayer
from .ops import scatter_mean, ssp

__all__ = ["EDGE_BASES", "GeoGNNLayer"]

EDGE_BASES = ("none", "rbf", "bbf-sbf")


def _evaluate(basis: nn.Module, r: Tensor, theta: Tensor) -> Tensor:
    return basis(r, theta) if isinstance(basis, SphericalBasis) else basis(r)


def _unit_rms_gain(basis: nn.Module, cutoff: float, grid: int = 64) -> float:
    """1 / RMS of ``basis`` over the disc ``r <= cutoff`` (area-uniform midpoint grid in
    r, uniform in theta; float64, no randomness)."""
    k = torch.arange(grid, dtype=torch.float64) + 0.5
    r = cutoff * torch.sqrt(k / grid)
    theta = k / grid * 2.0 * math.pi - math.pi
    rr, tt = torch.meshgrid(r, theta, indexing="ij")
    with torch.no_grad():
        values = _evaluate(basis, rr.flatten(), tt.flatten())
    return float(1.0 / values.pow(2).mean().sqrt())


class GeoGNNLayer(InteractionLayer):
    r"""GeoGNN interaction layer (the paper, Fig. 3/4): a SchNet-style interaction
    block whose continuous filter is the DimeConv of the Bessel and spherical bases,

    .. math::
        \mathbf{x}_j = \mathrm{ssp}(\mathbf{W}_{in} \mathbf{h}_j + \mathbf{b}_{in}),
        \qquad
        \mathbf{m}_{ij} = \mathbf{x}_j \odot \mathbf{W}_{bbf}\,\mathrm{BBF}(r_{ij})
        \odot \mathbf{W}_{sbf}\,\mathrm{SBF}(r_{ij}, \theta_{ij}),

    .. math::
        \mathbf{v}_i = \mathbf{W}_2\, \mathrm{ssp}\big(\mathbf{W}_1\,
        \mathrm{mean}_{j \in \mathcal{N}(i)} \mathbf{m}_{ij} + \mathbf{b}_1\big)
        + \mathbf{b}_2, \qquad \mathbf{h}'_i = \mathbf{h}_i + \mathbf{v}_i

    with :math:`\mathrm{ssp}(x) = \log(0.5 e^x + 0.5)` and :math:`\mathbf{W}_{bbf}`,
    :math:`\mathbf{W}_{sbf}` dense layers **without bias** mapping the bases to ``F``
    (:class:`~mrpp_agents.nn.basis.BesselBasis`,
    :class:`~mrpp_agents.nn.basis.SphericalBasis`). The residual update is the paper's
    eq. (4) and the shared convention of :class:`InteractionLayer` (``residual``). A robot
    sends :math:`\mathbf{x}_j` (it computes :math:`\mathbf{W}_{in}` itself).

    Ablations (paper Table III), ``edge_basis``:

    * ``"bbf-sbf"`` (default): the filter above;
    * ``"rbf"``: SchNet's filter :math:`\mathbf{m}_{ij} = \mathbf{x}_j \odot
      \mathbf{W}_{rbf}\, \mathrm{RBF}(r_{ij})` (Gaussians of the distance only,
      :class:`~mrpp_agents.nn.basis.GaussianBasis`);
    * ``"none"``: no geometry, :math:`\mathbf{m}_{ij} = \mathbf{x}_j`.

    ``angular_basis`` (``"legendre"``, the paper's :math:`Y_l^0(\theta)`, blind to the
    sign of :math:`\theta`; or ``"fourier"``, signed circular harmonics) only matters for
    ``"bbf-sbf"``; see :class:`~mrpp_agents.nn.basis.SphericalBasis`.

    **Why it starts hearing its neighbours** (measured by
    ``benchmarks/neighbour_signal.py``; ratio :math:`\lVert H(\mathcal G) -
    H(\varnothing)\rVert / \lVert H(\varnothing)\rVert` over linked robots of real
    15-robot grid snapshots, hops 2). With torch's default init (``init="torch"``) the
    neighbour term starts ~100x weaker than the robot's own feature (ratio 0.005-0.01,
    against 0.35-2 for the other GNNs): every ``nn.Linear`` shrinks a signal by
    ~:math:`1/\sqrt3`, each ssp halves it, the product of two filter projections and the
    mean over neighbours shrink it further, and the biases (~0.05) swamp what is left.
    Three choices fix it without changing the paper's function class:

    1. **Unit-RMS bases.** Each basis enters its dense layer multiplied by a fixed gain
       that gives it unit RMS over robots spread uniformly on the disc :math:`r \le
       r_{COM}` (:attr:`basis_gains`, computed once, deterministically). Raw BBF and SBF
       values are ~0.24 and ~0.07 RMS for ``c = 5``. The bias-free dense layer could
       absorb the constant, so the function class is unchanged.
    2. **Variance-preserving init** (``init="scaled"``, the default; in the spirit of
       DimeNet's scaled Glorot init): every weight :math:`\sim \mathcal N(0,
       g^2/\mathrm{fan_{in}})`, with :math:`g = 2` in front of an ssp (whose slope at 0
       is 1/2) and :math:`g = 1` elsewhere, and zero biases. Since ssp(0) = 0 a robot
       without neighbours then starts with :math:`\mathbf{v}_i = 0` (it keeps its own
       feature), and the neighbour term starts at the scale of the feature.
    3. **Basis cutoff above** :math:`r_{COM}` (``cutoff_scale``, default 1.5): every BBF
       and SBF function vanishes at its cutoff, so with ``c = r_COM`` (the paper) the
       filter of a neighbour at 4.95 m is ~1000x weaker than at 0.5 m, although edges
       longer than 4 m are a third to a half of all edges and their views add the most
       new area. With ``c = 1.5 r_COM`` the filter at the edge of the radio range keeps
       a useful fraction of its mean (measured in ``neighbour_signal.py --filter``).
       ``cutoff_scale=1`` is the paper's setting.

    Args:
        channels (int): feature size ``F``. (default: :obj:`128`)
        cutoff (float): the communication radius :math:`r_{COM}` in metres; the bases'
            cutoff is ``c = cutoff_scale * cutoff``. (default: :obj:`5.0`)
        edge_basis (str): ``"none"``, ``"rbf"`` or ``"bbf-sbf"``. (default: :obj:`"bbf-sbf"`)
        angular_basis (str): ``"legendre"`` or ``"fourier"``. (default: :obj:`"legendre"`)
        num_radial (int): ``N`` of BBF and SBF. (default: :obj:`6`)
        num_spherical (int): ``L`` of SBF. (default: :obj:`7`)
        num_gaussians (int): ``K`` of the ``"rbf"`` ablation. (default: :obj:`50`)
        envelope_exponent (int, optional): DimeNet's smooth cutoff on BBF and SBF
            (:class:`~mrpp_agents.nn.basis.Envelope`); :obj:`None` (the paper) for none.
            (default: :obj:`None`)
        cutoff_scale (float): ``c / r_COM``, ``>= 1``. (default: :obj:`1.5`)
        init (str): :data:`INITS` (see :class:`InteractionLayer`). (default: :obj:`"scaled"`)
        residual (bool): the paper's residual :math:`\mathbf{h}_i + \mathbf{v}_i`.
            (default: :obj:`True`)

    Shapes:
        - **inputs:** :math:`(n, F)`, :math:`(2, E)`, :math:`(E, 2)`
        - **output:** :math:`(n, F)`; message size ``M = F``
    """

    def __init__(
        self,
        channels: int = 128,
        cutoff: float = 5.0,
        edge_basis: str = "bbf-sbf",
        angular_basis: str = "legendre",
        num_radial: int = 6,
        num_spherical: int = 7,
        num_gaussians: int = 50,
        envelope_exponent: int | None = None,
        cutoff_scale: float = 1.5,
        init: str = "scaled",
        residual: bool = True,
    ) -> None:
        super().__init__()
        if edge_basis not in EDGE_BASES:
            raise ValueError(f"edge_basis must be one of {EDGE_BASES}, got {edge_basis!r}")
        if angular_basis not in ANGULAR_BASES:
            raise ValueError(f"angular_basis must be one of {ANGULAR_BASES}, got {angular_basis!r}")
        if not (isinstance(cutoff_scale, (int, float)) and 1.0 <= cutoff_scale < math.inf):
            raise ValueError(f"cutoff_scale must be a finite number >= 1, got {cutoff_scale!r}")
        self._configure(channels, channels, residual, init)
        self.cutoff, self.edge_basis, self.angular_basis = float(cutoff), edge_basis, angular_basis
        self.cutoff_scale = float(cutoff_scale)
        c = self.cutoff * self.cutoff_scale
        self.lin_in = nn.Linear(channels, channels)
        self.lin_out1 = nn.Linear(channels, channels)
        self.lin_out2 = nn.Linear(channels, channels)
        self.bases = nn.ModuleList()
        self.lin_bases = nn.ModuleList()
        if edge_basis == "bbf-sbf":
            self.bases.append(BesselBasis(num_radial, c, envelope_exponent))
            self.bases.append(
                SphericalBasis(num_spherical, num_radial, c, angular_basis, envelope_exponent)
            )
            self.lin_bases.append(nn.Linear(num_radial, channels, bias=False))
            self.lin_bases.append(nn.Linear(num_spherical * num_radial, channels, bias=False))
        elif edge_basis == "rbf":
            self.bases.append(GaussianBasis(num_gaussians, c))
            self.lin_bases.append(nn.Linear(num_gaussians, channels, bias=False))
        # unit RMS over the disc where edges exist (r < r_COM), whatever the basis cutoff
        self.basis_gains = [_unit_rms_gain(b, self.cutoff) for b in self.bases]
        self.reset_parameters()

    def init_gains(self) -> list[tuple[nn.Linear, float]]:
        before_ssp = 1.0 / SSP_SLOPE
        bases = [(lin, 1.0) for lin in self.lin_bases]
        return [
            (self.lin_in, before_ssp),
            (self.lin_out1, before_ssp),
            (self.lin_out2, 1.0),
            *bases,
        ]

    def send(self, h: Tensor) -> Tensor:
        return ssp(self.lin_in(h))

    def edge_filter(self, edge_attr: Tensor) -> Tensor | None:
        """The geometric filter :math:`\\odot_b \\mathbf{W}_b\\, \\mathrm{basis}_b`,
        (E, 2) -> (E, F), or :obj:`None` for ``edge_basis="none"``."""
        r, theta = edge_attr[:, 0], edge_attr[:, 1]
        out = None
        for basis, lin, gain in zip(self.bases, self.lin_bases, self.basis_gains):
            b = _evaluate(basis, r, theta) * gain
            out = lin(b) if out is None else out * lin(b)
        return out

    def update(self, h: Tensor, msg: Tensor, edge_attr: Tensor, index: Tensor) -> Tensor:
        filt = self.edge_filter(edge_attr)
        m = msg if filt is None else msg * filt
        agg = scatter_mean(m, index, h.shape[0])
        return self.lin_out2(ssp(self.lin_out1(agg)))

    def extra_repr(self) -> str:
        return (
            f"{super().extra_repr()}, cutoff={self.cutoff}, edge_basis={self.edge_basis!r}, "
            f"angular_basis={self.angular_basis!r}, cutoff_scale={self.cutoff_scale}"
        )
