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

Modules
    The shared contract (:class:`InteractionLayer`, :data:`INITS`, the ``"scaled"``
    initialisation) lives in :mod:`.interaction` and GeoGNN's layer (with
    :data:`EDGE_BASES`) in :mod:`.geognn_layer`; this module holds the GraphSAGE, MAGAT
    and g-GNN layers (every layer is importable from :mod:`mrpp_agents.nn`).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from .interaction import RELU_GAIN, InteractionLayer
from .ops import scatter_mean, scatter_sum, segment_softmax

__all__ = [
    "GGNNLayer",
    "MAGATLayer",
    "SAGELayer",
]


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
        return [(self.film[0], RELU_GAIN), (self.film[2], 1.0), (self.lin, RELU_GAIN)]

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
