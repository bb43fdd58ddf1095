r"""The policy network: encoder -> ``hops`` interaction layers -> action mapper.

========== ============================================ =====================================
name        interaction layer                            options (``**layer_options``)
========== ============================================ =====================================
cnn         none (encoder + mapper; ``hops`` ignored)    --
graphsage   :class:`~.layers.SAGELayer`                  ``residual=True``, ``init="scaled"``
magat       :class:`~.layers.MAGATLayer`                 ``heads=1``, ``bottleneck=None``,
                                                         ``residual``, ``init``
ggnn        :class:`~.layers.GGNNLayer`                  ``edge_hidden=64``, ``residual``,
                                                         ``init``
geognn      :class:`~.layers.GeoGNNLayer`                ``edge_basis="bbf-sbf"``,
                                                         ``angular_basis="legendre"``,
                                                         ``num_radial=6``, ``num_spherical=7``,
                                                         ``num_gaussians=50``,
                                                         ``envelope_exponent=None``,
                                                         ``cutoff_scale=1.5``, ``residual``,
                                                         ``init``
========== ============================================ =====================================

Choices (the brief leaves them open):

* ``"cnn"`` has no interaction layer, so ``hops`` is **ignored** for it and stored as 0
  (``PolicyNet("cnn", hops=2).hops == 0``), so that a sweep over models x hops can build
  every cell; for the GNNs ``hops`` must be 1, 2 or 3.
* Layer options are validated against the chosen layer (an unknown option is a
  ``ValueError``) and :meth:`PolicyNet.config` records every option with its resolved
  value, so a checkpoint rebuilds the same network even if a default changes later.
* The layers' distance scale is ``r_com``; GeoGNN's basis cutoff is ``cutoff_scale *
  r_com`` (1.5 by default; the paper's ``c = r_COM`` is ``cutoff_scale=1``; see
  :class:`~.layers.GeoGNNLayer` for why).
* Every GNN uses the same residual convention and initialisation by default
  (:class:`~.layers.InteractionLayer`), so comparisons are between message functions.
* **Old checkpoints.** A config written before the ``residual`` / ``init`` /
  ``cutoff_scale`` options existed is read with the values that version used
  (:data:`LEGACY_LAYER_OPTIONS`: no residual for GraphSAGE, MAGAT and g-GNN, torch's
  init, ``cutoff_scale=1``), so it rebuilds the network it was trained as.
* Each hop uses its own weights (layers are not shared across hops).

Decentralised execution: :meth:`PolicyNet.decentralised_forward` runs the same weights
robot by robot (each robot encodes only its own map, and at each hop reads only the
messages of its neighbours and the ``(r, theta)`` of those links); in ``eval()`` mode it
equals :meth:`PolicyNet.forward` up to float rounding (BatchNorm in training mode uses
batch statistics, so the two differ there).
"""

from __future__ import annotations

import inspect
from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor, nn

from .encoder import ActionMapper, MiniVGGEncoder
from .geognn_layer import GeoGNNLayer
from .inputs import check_graph, check_local_map
from .interaction import InteractionLayer
from .layers import GGNNLayer, MAGATLayer, SAGELayer

__all__ = ["LEGACY_LAYER_OPTIONS", "NETWORKS", "PAPER_ENCODER_CHANNELS", "PolicyNet"]

NETWORKS = ("cnn", "graphsage", "magat", "ggnn", "geognn")

#: The Mini-VGG block widths of the paper (§IV-A), the default encoder.
PAPER_ENCODER_CHANNELS = (32, 64, 128)

_LAYERS: dict[str, type[InteractionLayer] | None] = {
    "cnn": None,
    "graphsage": SAGELayer,
    "magat": MAGATLayer,
    "ggnn": GGNNLayer,
    "geognn": GeoGNNLayer,
}
_HOPS = (1, 2, 3)

LEGACY_LAYER_OPTIONS: dict[str, dict[str, Any]] = {
    "graphsage": {"residual": False, "init": "torch"},
    "magat": {"residual": False, "init": "torch"},
    "ggnn": {"residual": False, "init": "torch"},
    "geognn": {"residual": True, "init": "torch", "cutoff_scale": 1.0},
}
"""Layer options of configs saved before those options existed (the first release)."""
_WIRED = ("self", "channels", "cutoff")  # layer arguments that PolicyNet sets itself


def _layer_defaults(name: str) -> dict[str, Any]:
    """The options of network ``name``'s layer with their defaults (from its signature)."""
    cls = _LAYERS[name]
    if cls is None:
        return {}
    params = inspect.signature(cls.__init__).parameters.values()
    return {p.name: p.default for p in params if p.name not in _WIRED}


class PolicyNet(nn.Module):
    r"""Decentralised policy for the MRPP env (paper §IV-A and its baselines):

    .. math::
        \mathbf{h}^{(0)}_i = \mathrm{Enc}(\mathbf{x}_i), \qquad
        \mathbf{h}^{(l+1)} = \mathrm{Layer}_l(\mathbf{h}^{(l)}, \mathcal{E}, \{(r_{ij},
        \theta_{ij})\}), \qquad \mathbf{o}_i = \mathrm{Map}(\mathbf{h}^{(hops)}_i)

    with :class:`~.encoder.MiniVGGEncoder`, the layer of ``name`` (see the module table)
    and :class:`~.encoder.ActionMapper`.

    Args:
        name (str): one of :data:`NETWORKS`.
        hops (int): number of interaction layers, 1..3 (ignored for ``"cnn"``).
            (default: :obj:`2`)
        features (int): feature size ``F``. (default: :obj:`128`)
        map_size (int): local-map side ``d``. (default: :obj:`40`)
        n_actions (int): number of actions. (default: :obj:`9`)
        r_com (float): communication radius in metres, the layers' cutoff ``c``.
            (default: :obj:`5.0`)
        encoder_channels (Sequence[int]): the encoder's three block widths
            (:class:`~.encoder.MiniVGGEncoder`). The default is the paper's Mini-VGG
            (~55 MFLOP per robot forward); ``(16, 32, 64)`` costs ~3.6x less per training
            step on a CPU (``benchmarks/encoder_cost.py``), an option beyond the paper.
            (default: :data:`PAPER_ENCODER_CHANNELS`)
        in_channels (int): local-map channels ``C``: 3 (the paper's), one more for
            each channel beyond the paper (the own trail, ``EnvConfig.trail_length >
            0``; the obstacle memory, ``EnvConfig.memory_scale > 0``).
            :meth:`config` records it only when it is not 3, so the configs of existing
            runs are unchanged and a config without it rebuilds 3. (default: :obj:`3`)
        **layer_options: options of the interaction layer (module table).

    Shapes:
        - **inputs:** ``local_map`` :math:`(n, C, d, d)` float32 (``C = in_channels``), ``edge_index``
          :math:`(2, E)` int64 (row 0 source ``j``, row 1 target ``i``), ``edge_attr``
          :math:`(E, 2)` float32 (r metres, theta radians)
        - **output:** logits :math:`(n, n_{actions})`
    """

    def __init__(
        self,
        name: str,
        hops: int = 2,
        features: int = 128,
        map_size: int = 40,
        n_actions: int = 9,
        r_com: float = 5.0,
        encoder_channels: Sequence[int] = PAPER_ENCODER_CHANNELS,
        in_channels: int = 3,
        **layer_options: Any,
    ) -> None:
        super().__init__()
        if name not in NETWORKS:
            raise ValueError(f"name must be one of {NETWORKS}, got {name!r}")
        if name == "cnn":
            hops = 0
        elif isinstance(hops, bool) or hops not in _HOPS:
            raise ValueError(f"hops must be one of {_HOPS} for {name!r}, got {hops!r}")
        for arg, value in (
            ("features", features),
            ("map_size", map_size),
            ("n_actions", n_actions),
            ("in_channels", in_channels),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{arg} must be a positive int, got {value!r}")
        if not float(r_com) > 0:
            raise ValueError(f"r_com must be > 0, got {r_com!r}")
        options = _layer_defaults(name)
        unknown = sorted(set(layer_options) - set(options))
        if unknown:
            raise ValueError(
                f"unknown layer option(s) {unknown} for {name!r}; allowed: {sorted(options)}"
            )
        options.update(layer_options)

        self.name, self.hops, self.features = name, int(hops), features
        self.map_size, self.n_actions, self.r_com = map_size, n_actions, float(r_com)
        self.layer_options = options
        self.in_channels = in_channels
        self.encoder = MiniVGGEncoder(in_channels, map_size, features, encoder_channels)
        self.layers = nn.ModuleList(self._make_layer() for _ in range(self.hops))
        self.mapper = ActionMapper(features, n_actions)

    def _make_layer(self) -> InteractionLayer:
        cls = _LAYERS[self.name]
        assert cls is not None
        wired = {"channels": self.features}
        if "cutoff" in inspect.signature(cls.__init__).parameters:
            wired["cutoff"] = self.r_com
        return cls(**wired, **self.layer_options)

    def reset_parameters(self) -> None:
        """Re-initialise every weight (each part's own init: torch's default for the
        encoder and mapper, the layers' ``init``; seed with ``torch.manual_seed``)."""
        self.encoder.reset_parameters()
        for layer in self.layers:
            layer.reset_parameters()
        self.mapper.reset_parameters()

    # -- the three stages ------------------------------------------------------------------

    def encode(self, local_map: Tensor) -> Tensor:
        """Observation features, (n, C, d, d) -> (n, F)."""
        return self.encoder(local_map)

    def interact(self, h: Tensor, edge_index: Tensor, edge_attr: Tensor) -> Tensor:
        """All ``hops`` interaction layers, (n, F) -> (n, F) (identity for ``"cnn"``).

        Raises:
            ValueError: a graph that is not one of ``n`` robots (:func:`.inputs.check_graph`).
        """
        check_graph(h.shape[0], edge_index, edge_attr)
        for layer in self.layers:
            h = layer(h, edge_index, edge_attr)
        return h

    def decide(self, h: Tensor) -> Tensor:
        """Action logits, (n, F) -> (n, n_actions)."""
        return self.mapper(h)

    def forward(self, local_map: Tensor, edge_index: Tensor, edge_attr: Tensor) -> Tensor:
        """Logits (n, n_actions) of a team (shapes: the class docstring; n may be 0).

        Raises:
            ValueError: a ``local_map`` of another map size or a bad graph
                (:mod:`.inputs`).
        """
        check_local_map(local_map, self.map_size, self.in_channels)
        return self.decide(self.interact(self.encode(local_map), edge_index, edge_attr))

    def decentralised_forward(
        self, local_map: Tensor, edge_index: Tensor, edge_attr: Tensor
    ) -> Tensor:
        """:meth:`forward`, executed robot by robot as on the real team.

        Robot ``i`` encodes only ``local_map[i]``; at each hop every robot broadcasts
        ``layer.send`` of its own current feature, and robot ``i`` updates only its own
        feature from the messages of its in-neighbours and the ``(r, theta)`` of those
        edges (it never sees the team's feature matrix). Slow (Python loops); it exists
        to check that the batched :meth:`forward` is decentralisable. Equal to
        :meth:`forward` in ``eval()`` mode.

        Shapes and errors: as :meth:`forward`.
        """
        check_local_map(local_map, self.map_size, self.in_channels)
        n = local_map.shape[0]
        check_graph(n, edge_index, edge_attr)
        src, dst = edge_index[0], edge_index[1]
        inbox = [torch.nonzero(dst == i).flatten() for i in range(n)]
        h = [self.encode(local_map[i : i + 1]) for i in range(n)]  # each (1, F)
        for layer in self.layers:
            outbox = [layer.send(h_i) for h_i in h]  # what each robot broadcasts, (1, M)
            new_h = []
            for i in range(n):
                edges = inbox[i]
                heard = [outbox[int(j)] for j in src[edges]]
                msg = torch.cat(heard) if heard else h[i].new_zeros(0, layer.message_channels)
                index = torch.zeros(len(edges), dtype=torch.long, device=h[i].device)
                new_h.append(layer.receive(h[i], msg, edge_attr[edges], index))
            h = new_h
        if not h:  # an empty team
            return self.decide(local_map.new_zeros(0, self.features))
        return torch.cat([self.decide(h_i) for h_i in h])

    # -- bookkeeping -----------------------------------------------------------------------

    def message_bytes_per_step(self) -> int:
        """Bytes one robot broadcasts per env step: the sum over hops of the message
        size times the parameters' element size (``hops * F * 4`` for float32; 0 for
        ``"cnn"``; ``hops * bottleneck * 4`` for a MAGAT bottleneck)."""
        size = next(self.parameters()).element_size()
        return int(sum(layer.message_channels for layer in self.layers) * size)

    def num_parameters(self) -> int:
        """Number of learnable scalars."""
        return int(sum(p.numel() for p in self.parameters()))

    def config(self) -> dict[str, Any]:
        """JSON-able constructor arguments, with every layer option resolved:
        ``PolicyNet.from_config(net.config())`` rebuilds the same architecture."""
        return {
            "name": self.name,
            "hops": self.hops,
            "features": self.features,
            "map_size": self.map_size,
            "n_actions": self.n_actions,
            "r_com": self.r_com,
            "encoder_channels": list(self.encoder.channels),
            **({} if self.in_channels == 3 else {"in_channels": self.in_channels}),
            **self.layer_options,
        }

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> PolicyNet:
        """Inverse of :meth:`config` (weights not included: ``load_state_dict`` them).
        Options missing from an old config take their :data:`LEGACY_LAYER_OPTIONS`."""
        legacy = LEGACY_LAYER_OPTIONS.get(config.get("name"), {})
        return cls(**{**legacy, **config})

    def extra_repr(self) -> str:
        return f"name={self.name!r}, hops={self.hops}"
