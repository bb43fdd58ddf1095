r"""Interaction layers: one round of neighbour communication each (one "hop").

Every layer is an :class:`InteractionLayer` with the same call,
``layer(h, edge_index, edge_attr) -> h'``, on the flat team graph of
:mod:`mrpp_env.graph` (row 0 of ``edge_index`` = source ``j``, row 1 = target ``i``,
``edge_attr = (r_ij [m], theta_ij [rad])``; messages flow ``j -> i``).

The computation is split at the radio so that decentralised execution is the same code:

* :meth:`InteractionLayer.send` -- what a robot computes from its own feature and
  broadcasts, ``(n, F) -> (n, M)`` (``M`` = :attr:`InteractionLayer.message_channels`);
* :meth:`InteractionLayer.receive` -- what a robot computes from its own feature, the
  messages it received and the geometry of those links.

``forward(h, edge_index, edge_attr) == receive(h, send(h)[src], edge_attr, dst)``.
Aggregations are over each robot's neighbours only (mean, or attention softmax), so
every layer is permutation-equivariant and a robot without neighbours simply gets no
message (zeros, never NaN).

========================  ==================================================================
:class:`SAGELayer`         GraphSAGE (Hamilton et al. 2017), mean aggregation
:class:`MAGATLayer`        message-aware graph attention (Li et al. 2021)
:class:`GGNNLayer`         g-GNN with FiLM edge encoding of (r, theta) (Zhou et al. 2022)
:class:`GeoGNNLayer`       GeoGNN interaction layer with DimeConv (the paper, Fig. 3/4)
========================  ==================================================================
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from .basis import ANGULAR_BASES, BesselBasis, GaussianBasis, SphericalBasis
from .ops import scatter_mean, scatter_sum, segment_softmax, ssp

__all__ = [
    "EDGE_BASES",
    "INITS",
    "GGNNLayer",
    "GeoGNNLayer",
    "InteractionLayer",
    "MAGATLayer",
    "SAGELayer",
]

EDGE_BASES = ("none", "rbf", "bbf-sbf")
INITS = ("scaled", "torch")
"""Initialisations of every interaction layer: ``"scaled"`` (the default; see
:class:`InteractionLayer`) or ``"torch"`` (``nn.Linear``'s own default, the first
release's, with which GeoGNN started ~100x deaf)."""

_SSP_SLOPE = 0.5  # ssp'(0): a shifted softplus halves a small signal
_RELU_GAIN = math.sqrt(2.0)  # a ReLU halves the second moment of a symmetric signal


def _scaled_init(lin: nn.Linear, gain: float = 1.0) -> None:
    """Weights ~ N(0, (gain / sqrt(fan_in))^2) -- each output keeps ``gain`` times the
    RMS of a unit-RMS input -- and a zero bias."""
    nn.init.normal_(lin.weight, std=gain / math.sqrt(lin.in_features))
    if lin.bias is not None:
        nn.init.zeros_(lin.bias)


class InteractionLayer(nn.Module):
    r"""Base class: ``forward = receive(h, send(h)[src], edge_attr, dst)``.

    Subclasses implement :meth:`send` (default: identity, ``M = F``), :meth:`update`
    and :meth:`init_gains`, and call :meth:`_configure` in their constructor.

    **One residual convention for every layer.** :meth:`receive` returns

    .. math::
        \mathbf{h}'_i = \mathbf{h}_i + \mathbf{u}_i \quad (\texttt{residual=True},
        \text{ the default of every layer}) \qquad\text{or}\qquad
        \mathbf{h}'_i = \mathbf{u}_i \quad (\texttt{residual=False})

    with :math:`\mathbf{u}_i` = :meth:`update`, the layer's own message function. The
    same default for every GNN makes a comparison between layers a comparison between
    message functions, not between skip connections (GeoGNN's update is the paper's
    residual eq. (4); GraphSAGE, MAGAT and g-GNN gain the same skip).

    Shapes:
        - **inputs:** node features :math:`(n, F)`, edge indices :math:`(2, E)` int64,
          edge attributes :math:`(E, 2)` = (r metres, theta radians)
        - **output:** node features :math:`(n, F)`
    """

    channels: int
    message_channels: int
    residual: bool = True
    init: str = "scaled"

    def _configure(self, channels: int, message_channels: int, residual: bool, init: str) -> None:
        """Shared constructor bookkeeping (call after ``nn.Module.__init__``)."""
        if not isinstance(residual, bool):
            raise ValueError(f"residual must be a bool, got {residual!r}")
        if init not in INITS:
            raise ValueError(f"init must be one of {INITS}, got {init!r}")
        self.channels, self.message_channels = channels, message_channels
        self.residual, self.init = residual, init

    def init_gains(self) -> list[tuple[nn.Linear, float]]:
        """Every ``nn.Linear`` of the layer with its ``"scaled"`` initialisation gain."""
        raise NotImplementedError

    def reset_parameters(self) -> None:
        """Re-initialise every weight (``self.init``; seed with ``torch.manual_seed``)."""
        for lin, gain in self.init_gains():
            if self.init == "torch":
                lin.reset_parameters()
            else:
                _scaled_init(lin, gain)

    def send(self, h: Tensor) -> Tensor:
        """Sender side: the message each robot broadcasts, (n, F) -> (n, M)."""
        return h

    def update(self, h: Tensor, msg: Tensor, edge_attr: Tensor, index: Tensor) -> Tensor:
        r"""The layer's message function :math:`\mathbf{u}` (see the class docstring).

        Args:
            h: (k, F) the receivers' own features.
            msg: (E, M) one received message per incoming edge (``send`` of its source).
            edge_attr: (E, 2) (r, theta) of those edges, seen from the receiver.
            index: (E,) int64 receiver of each edge, in ``[0, k)``.

        Returns:
            (k, F) the update.
        """
        raise NotImplementedError

    def receive(self, h: Tensor, msg: Tensor, edge_attr: Tensor, index: Tensor) -> Tensor:
        """Receiver side: ``h + update(...)`` (or ``update(...)`` without the residual);
        arguments as :meth:`update`. Returns (k, F) updated features."""
        u = self.update(h, msg, edge_attr, index)
        return h + u if self.residual else u

    def forward(self, h: Tensor, edge_index: Tensor, edge_attr: Tensor) -> Tensor:
        src, dst = edge_index[0], edge_index[1]
        return self.receive(h, self.send(h)[src], edge_attr, dst)

    def extra_repr(self) -> str:
        return (
            f"channels={self.channels}, message_channels={self.message_channels}, "
            f"residual={self.residual}, init={self.init!r}"
        )


class SAGELayer(InteractionLayer):
    r"""GraphSAGE layer with mean aggregation (Hamilton et al. 2017):

    .. math::
        \mathbf{u}_i = \mathrm{ReLU}\Big(\mathbf{W}_1 \mathbf{h}_i + \mathbf{b} +
        \mathbf{W}_2 \cdot \mathrm{mean}_{j \in \mathcal{N}(i)} \mathbf{h}_j\Big),
        \qquad \mathbf{h}'_i = \mathbf{h}_i + \mathbf{u}_i

    (the mean is 0 for a robot without neighbours; the skip is the shared residual
    convention of :class:`InteractionLayer`). Ignores the edge geometry.

    Args:
        channels (int): feature size ``F``. (default: :obj:`128`)
        residual (bool): the shared skip of :class:`InteractionLayer`; :obj:`False` is
            the original layer. (default: :obj:`True`)
        init (str): :data:`INITS` (see :class:`InteractionLayer`). (default: :obj:`"scaled"`)

    Shapes:
        - **inputs:** :math:`(n, F)`, :math:`(2, E)`, :math:`(E, 2)` (unused)
        - **output:** :math:`(n, F)`; message size ``M = F``
    """

    def __init__(self, channels: int = 128, residual: bool = True, init: str = "scaled") -> None:
        super().__init__()
        self._configure(channels, channels, residual, init)
        self.lin_self = nn.Linear(channels, channels)
        self.lin_neigh = nn.Linear(channels, channels, bias=False)
        self.reset_parameters()

    def init_gains(self) -> list[tuple[nn.Linear, float]]:
        # the sum of two unit-RMS terms has second moment 2; the ReLU halves it
        return [(self.lin_self, 1.0), (self.lin_neigh, 1.0)]

    def update(self, h: Tensor, msg: Tensor, edge_attr: Tensor, index: Tensor) -> Tensor:
        agg = scatter_mean(msg, index, h.shape[0])
        return torch.relu(self.lin_self(h) + self.lin_neigh(agg))


class MAGATLayer(InteractionLayer):
    r"""Message-aware graph attention layer (Li et al. 2021, MAGAT), key-query form:

    .. math::
        e^{(k)}_{ij} = \frac{(\mathbf{W}^{(k)}_q \mathbf{h}_i)^\top
        (\mathbf{W}^{(k)}_k \mathbf{z}_j)}{\sqrt{d}}, \qquad
        \alpha^{(k)}_{ij} = \mathrm{softmax}_{j \in \mathcal{N}(i)} e^{(k)}_{ij},

    .. math::
        \mathbf{u}_i = \mathrm{ReLU}\Big(\mathbf{W}_{self} \mathbf{h}_i + \mathbf{b} +
        \big\Vert_{k=1}^{H} \sum_{j \in \mathcal{N}(i)} \alpha^{(k)}_{ij}
        \mathbf{W}^{(k)}_v \mathbf{z}_j\Big), \qquad
        \mathbf{h}'_i = \mathbf{h}_i + \mathbf{u}_i

    with :math:`H` heads of width :math:`d = F / H` (concatenated) and the message
    :math:`\mathbf{z}_j = \mathbf{h}_j` or, with a ``bottleneck`` of size :math:`B`,
    :math:`\mathbf{z}_j = \mathbf{W}_b \mathbf{h}_j \in \mathbb{R}^B` (the robot then
    sends ``B`` instead of ``F`` numbers per hop). The score
    :math:`\mathbf{h}_i^\top \mathbf{W} \mathbf{h}_j` of Li et al. is the same bilinear
    form with :math:`\mathbf{W} = \mathbf{W}_q^\top \mathbf{W}_k / \sqrt d` (rank
    :math:`\le d`). The softmax runs over the neighbours only (a segment softmax over the
    incoming edges); a robot without neighbours gets :math:`\mathrm{ReLU}(\mathbf{W}_{self}
    \mathbf{h}_i + \mathbf{b})`. Ignores the edge geometry, as the original.

    Args:
        channels (int): feature size ``F``. (default: :obj:`128`)
        heads (int): number of attention heads ``H``, dividing ``F``. (default: :obj:`1`)
        bottleneck (int, optional): message size ``B``; :obj:`None` sends ``h`` itself.
            (default: :obj:`None`)
        residual (bool): the shared skip of :class:`InteractionLayer`; :obj:`False` is
            the original layer. (default: :obj:`True`)
        init (str): :data:`INITS` (see :class:`InteractionLayer`). (default: :obj:`"scaled"`)

    Shapes:
        - **inputs:** :math:`(n, F)`, :math:`(2, E)`, :math:`(E, 2)` (unused)
        - **output:** :math:`(n, F)`; message size ``M = B`` or ``F``
    """

    def __init__(
        self,
        channels: int = 128,
        heads: int = 1,
        bottleneck: int | None = None,
        residual: bool = True,
        init: str = "scaled",
    ) -> None:
        super().__init__()
        if heads < 1 or channels % heads:
            raise ValueError(
                f"heads must be a positive divisor of channels={channels}, got {heads}"
            )
        if bottleneck is not None and bottleneck < 1:
            raise ValueError(f"bottleneck must be None or >= 1, got {bottleneck}")
        self._configure(channels, channels if bottleneck is None else bottleneck, residual, init)
        self.heads, self.bottleneck = heads, bottleneck
        self.head_channels = channels // heads
        m = self.message_channels
        self.lin_bottleneck = None if bottleneck is None else nn.Linear(channels, m, bias=False)
        self.lin_query = nn.Linear(channels, channels, bias=False)
        self.lin_key = nn.Linear(m, channels, bias=False)
        self.lin_value = nn.Linear(m, channels, bias=False)
        self.lin_self = nn.Linear(channels, channels)
        self.reset_parameters()

    def init_gains(self) -> list[tuple[nn.Linear, float]]:
        lins = [self.lin_query, self.lin_key, self.lin_value, self.lin_self]
        if self.lin_bottleneck is not None:
            lins.append(self.lin_bottleneck)
        return [(lin, 1.0) for lin in lins]

    def send(self, h: Tensor) -> Tensor:
        return h if self.lin_bottleneck is None else self.lin_bottleneck(h)

    def update(self, h: Tensor, msg: Tensor, edge_attr: Tensor, index: Tensor) -> Tensor:
        n, heads, d = h.shape[0], self.heads, self.head_channels
        query = self.lin_query(h).view(n, heads, d)[index]  # (E, H, d)
        key = self.lin_key(msg).view(-1, heads, d)
        value = self.lin_value(msg).view(-1, heads, d)
        score = (query * key).sum(-1) / math.sqrt(d)  # (E, H)
        alpha = segment_softmax(score, index, n)
        agg = scatter_sum(alpha.unsqueeze(-1) * value, index, n).view(n, self.channels)
        return torch.relu(self.lin_self(h) + agg)

    def extra_repr(self) -> str:
        return f"{super().extra_repr()}, heads={self.heads}, bottleneck={self.bottleneck}"


class GGNNLayer(InteractionLayer):
    r"""g-GNN layer (Zhou et al. 2022): neighbour features modulated by a FiLM
    encoding of the relative position,

    .. math::
        (\boldsymbol\gamma_{ij}, \boldsymbol\beta_{ij}) =
        \mathrm{MLP}\big(r_{ij}/c,\ \cos\theta_{ij},\ \sin\theta_{ij}\big), \qquad
        \mathbf{m}_{ij} = \boldsymbol\gamma_{ij} \odot \mathbf{h}_j + \boldsymbol\beta_{ij},

    .. math::
        \mathbf{u}_i = \mathrm{ReLU}\Big(\mathbf{W} \big[\mathbf{h}_i \,\Vert\,
        \mathrm{mean}_{j \in \mathcal{N}(i)} \mathbf{m}_{ij}\big] + \mathbf{b}\Big),
        \qquad \mathbf{h}'_i = \mathbf{h}_i + \mathbf{u}_i

    with the MLP ``Linear(3, hidden) - ReLU - Linear(hidden, 2F)``. Uses the signed
    bearing, so it distinguishes mirrored layouts. With ``init="scaled"`` the FiLM
    starts as a random modulation around identity: :math:`\boldsymbol\gamma_{ij} = 1 +
    \mathcal O(1)` noise (bias 1) and :math:`\boldsymbol\beta_{ij} = 0` (zero weights
    and bias, which learn from the first step), so the message is the neighbour's
    feature, not a geometry-only offset.

    Args:
        channels (int): feature size ``F``. (default: :obj:`128`)
        cutoff (float): distance scale ``c`` in metres (``r_com``). (default: :obj:`5.0`)
        edge_hidden (int): hidden width of the FiLM MLP. (default: :obj:`64`)
        residual (bool): the shared skip of :class:`InteractionLayer`; :obj:`False` is
            the original layer. (default: :obj:`True`)
        init (str): :data:`INITS` (see :class:`InteractionLayer`). (default: :obj:`"scaled"`)

    Shapes:
        - **inputs:** :math:`(n, F)`, :math:`(2, E)`, :math:`(E, 2)`
        - **output:** :math:`(n, F)`; message size ``M = F``
    """

    def __init__(
        self,
        channels: int = 128,
        cutoff: float = 5.0,
        edge_hidden: int = 64,
        residual: bool = True,
        init: str = "scaled",
    ) -> None:
        super().__init__()
        self._configure(channels, channels, residual, init)
        self.cutoff, self.edge_hidden = float(cutoff), edge_hidden
        self.film = nn.Sequential(
            nn.Linear(3, edge_hidden), nn.ReLU(), nn.Linear(edge_hidden, 2 * channels)
        )
        self.lin = nn.Linear(2 * channels, channels)
        self.reset_parameters()

    def init_gains(self) -> list[tuple[nn.Linear, float]]:
        return [(self.film[0], _RELU_GAIN), (self.film[2], 1.0), (self.lin, _RELU_GAIN)]

    def reset_parameters(self) -> None:
        super().reset_parameters()
        if self.init == "scaled":
            with torch.no_grad():  # gamma = 1 + noise, beta = 0 (see the class docstring)
                out = self.film[2]
                out.bias[: self.channels] = 1.0
                out.weight[self.channels :] = 0.0

    def update(self, h: Tensor, msg: Tensor, edge_attr: Tensor, index: Tensor) -> Tensor:
        r, theta = edge_attr[:, 0], edge_attr[:, 1]
        geo = torch.stack([r / self.cutoff, torch.cos(theta), torch.sin(theta)], dim=-1)
        gamma, beta = self.film(geo).chunk(2, dim=-1)
        agg = scatter_mean(gamma * msg + beta, index, h.shape[0])
        return torch.relu(self.lin(torch.cat([h, agg], dim=-1)))

    def extra_repr(self) -> str:
        return f"{super().extra_repr()}, cutoff={self.cutoff}, edge_hidden={self.edge_hidden}"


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
        before_ssp = 1.0 / _SSP_SLOPE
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
