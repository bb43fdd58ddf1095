r"""The contract every interaction layer implements: :class:`InteractionLayer` (one hop,
split at the radio into :meth:`~InteractionLayer.send` and
:meth:`~InteractionLayer.receive`, with the shared residual convention), the
initialisations :data:`INITS` and the ``"scaled"`` initialisation itself
(:func:`scaled_init`, with the gains in front of a ReLU and of a shifted softplus).

The concrete layers: :mod:`.layers` (GraphSAGE, MAGAT, g-GNN)
and :mod:`.geognn_layer` (GeoGNN).
"""

from __future__ import annotations

import math

from torch import Tensor, nn

__all__ = ["INITS", "RELU_GAIN", "SSP_SLOPE", "InteractionLayer", "scaled_init"]

INITS = ("scaled", "torch")
"""Initialisations of every interaction layer: ``"scaled"`` (the default; see
:class:`InteractionLayer`) or ``"torch"`` (``nn.Linear``'s own default, the first
release's, with which GeoGNN started ~100x deaf)."""

SSP_SLOPE = 0.5  # ssp'(0): a shifted softplus halves a small signal
RELU_GAIN = math.sqrt(2.0)  # a ReLU halves the second moment of a symmetric signal


def scaled_init(lin: nn.Linear, gain: float = 1.0) -> None:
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
                scaled_init(lin, gain)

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
