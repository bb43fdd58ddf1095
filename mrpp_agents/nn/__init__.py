"""Neural networks of the MRPP policies (torch only; no torch_geometric).

Pieces
    :class:`PolicyNet` (:mod:`.network`)
        encoder -> ``hops`` interaction layers -> action mapper, for every name in
        :data:`NETWORKS`; batched and robot-by-robot (decentralised) execution.
    :mod:`.encoder`
        :class:`MiniVGGEncoder`, :class:`ActionMapper` (shared by every policy).
    :mod:`.layers`
        :class:`SAGELayer`, :class:`MAGATLayer`, :class:`GGNNLayer`, :class:`GeoGNNLayer`
        (re-exported from :mod:`.geognn_layer`); the contract they share,
        :class:`InteractionLayer` and :data:`INITS`, is :mod:`.interaction`'s.
    :mod:`.basis`
        :class:`BesselBasis`, :class:`SphericalBasis`, :class:`GaussianBasis`,
        :class:`Envelope`, :func:`spherical_jn`, :func:`spherical_jn_zeros`.
    :mod:`.ops`
        scatter mean / sum, segment softmax, shifted softplus.
    :mod:`.inputs`
        :func:`~.inputs.check_graph`, :func:`~.inputs.check_local_map`: the checks of a
        team's inputs that :class:`PolicyNet` and the exported runtime share.

Graph convention (:mod:`mrpp_env.graph`): flat disjoint union of teams, ``edge_index``
(2, E) int64 with row 0 = source ``j`` (neighbour) and row 1 = target ``i``;
``edge_attr`` (E, 2) float32 ``(r_ij [m], theta_ij [rad])``; messages flow ``j -> i``.
"""

from .basis import (
    ANGULAR_BASES,
    BesselBasis,
    Envelope,
    GaussianBasis,
    SphericalBasis,
    fourier_harmonics,
    legendre,
    spherical_jn,
    spherical_jn_zeros,
)
from .encoder import ActionMapper, MiniVGGEncoder
from .geognn_layer import EDGE_BASES, GeoGNNLayer
from .interaction import INITS, InteractionLayer
from .layers import GGNNLayer, MAGATLayer, SAGELayer
from .network import LEGACY_LAYER_OPTIONS, NETWORKS, PAPER_ENCODER_CHANNELS, PolicyNet
from .ops import ShiftedSoftplus, scatter_mean, scatter_sum, segment_softmax, ssp

__all__ = [
    "ANGULAR_BASES",
    "EDGE_BASES",
    "INITS",
    "LEGACY_LAYER_OPTIONS",
    "NETWORKS",
    "PAPER_ENCODER_CHANNELS",
    "ActionMapper",
    "BesselBasis",
    "Envelope",
    "GGNNLayer",
    "GaussianBasis",
    "GeoGNNLayer",
    "InteractionLayer",
    "MAGATLayer",
    "MiniVGGEncoder",
    "PolicyNet",
    "SAGELayer",
    "ShiftedSoftplus",
    "SphericalBasis",
    "fourier_harmonics",
    "legendre",
    "scatter_mean",
    "scatter_sum",
    "segment_softmax",
    "spherical_jn",
    "spherical_jn_zeros",
    "ssp",
]
