r"""Shared parts of every policy: the mini-VGG sensory encoder and the action mapper.

:class:`MiniVGGEncoder` turns a robot's 3-channel local map (obstacle boundary,
teammates, goal; :mod:`mrpp_env`) into an ``F``-dimensional feature, the only thing a
robot shares with its neighbours; :class:`ActionMapper` turns a (fused) feature into the
logits of the 9 actions (0..7 = direction ``n pi / 4``, 8 = stop).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

__all__ = ["ActionMapper", "MiniVGGEncoder"]


class MiniVGGEncoder(nn.Module):
    r"""Mini-VGG encoder (paper §IV-A; Simonyan & Zisserman 2014):

    .. math::
        \mathbf{f} = \mathbf{W}\,\mathrm{flatten}\Big(\mathop{\bigcirc}_{k=1}^{3}
        \big[\mathrm{CBR}_{c_k \to c_k} \circ \mathrm{MaxPool}_2 \circ
        \mathrm{CBR}_{c_{k-1} \to c_k}\big](\mathbf{x})\Big) + \mathbf{b}

    with :math:`\mathrm{CBR}` = Conv3x3 (padding 1, no bias) - BatchNorm2d - ReLU, i.e.
    three blocks ``[Conv-BN-ReLU-MaxPool2, Conv-BN-ReLU]`` and a final linear layer to
    ``F``. Each max-pool floors the side, so the flattened size is
    ``channels[-1] * (map_size // 8) ** 2`` (3200 for the defaults).

    BatchNorm makes training-mode outputs depend on the batch; use ``eval()`` for
    execution (where robot-by-robot and batched encodings coincide).

    Args:
        in_channels (int): map channels. (default: :obj:`3`)
        map_size (int): side ``d`` of the square local map, ``>= 8``. (default: :obj:`40`)
        features (int): output size ``F``. (default: :obj:`128`)
        channels (Sequence[int]): the three block widths. (default: :obj:`(32, 64, 128)`)

    Shapes:
        - **input:** local maps :math:`(n, C_{in}, d, d)` float
        - **output:** features :math:`(n, F)`
    """

    def __init__(
        self,
        in_channels: int = 3,
        map_size: int = 40,
        features: int = 128,
        channels: Sequence[int] = (32, 64, 128),
    ) -> None:
        super().__init__()
        channels = tuple(int(c) for c in channels)
        if len(channels) != 3 or min(channels) < 1:
            raise ValueError(f"channels must be 3 positive ints, got {channels}")
        if map_size < 8:
            raise ValueError(f"map_size must be >= 8 (three 2x poolings), got {map_size}")
        self.in_channels, self.map_size, self.features = in_channels, map_size, features
        self.channels = channels

        def cbr(c_in: int, c_out: int) -> list[nn.Module]:
            return [
                nn.Conv2d(c_in, c_out, 3, padding=1, bias=False),
                nn.BatchNorm2d(c_out),
                nn.ReLU(inplace=True),
            ]

        layers: list[nn.Module] = []
        c_prev = in_channels
        for c in channels:
            layers += [*cbr(c_prev, c), nn.MaxPool2d(2), *cbr(c, c)]
            c_prev = c
        self.convs = nn.Sequential(*layers)
        side = map_size // 8
        self.lin = nn.Linear(channels[-1] * side * side, features)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        for m in self.modules():
            if isinstance(m, (nn.Conv2d, nn.BatchNorm2d, nn.Linear)):
                m.reset_parameters()

    def forward(self, x: Tensor) -> Tensor:
        return self.lin(torch.flatten(self.convs(x), 1))

    def extra_repr(self) -> str:
        return f"map_size={self.map_size}, features={self.features}"


class ActionMapper(nn.Module):
    r"""Action mapper (paper §IV-A): a two-layer MLP from features to action logits,

    .. math::
        \mathbf{o} = \mathbf{W}_2\,\mathrm{ReLU}(\mathbf{W}_1 \mathbf{h} + \mathbf{b}_1)
        + \mathbf{b}_2, \qquad a = \arg\max_k o_k = \arg\max_k \mathrm{softmax}(\mathbf{o})_k

    Args:
        features (int): input size ``F``. (default: :obj:`128`)
        n_actions (int): number of actions. (default: :obj:`9`)

    Shapes:
        - **input:** :math:`(n, F)`
        - **output:** logits :math:`(n, n_{actions})`
    """

    def __init__(self, features: int = 128, n_actions: int = 9) -> None:
        super().__init__()
        self.lin1 = nn.Linear(features, features)
        self.lin2 = nn.Linear(features, n_actions)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        self.lin1.reset_parameters()
        self.lin2.reset_parameters()

    def forward(self, h: Tensor) -> Tensor:
        return self.lin2(torch.relu(self.lin1(h)))
