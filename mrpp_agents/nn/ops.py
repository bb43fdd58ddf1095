r"""Small graph primitives on the flat ``edge_index`` layout (no torch_geometric).

Convention (:mod:`mrpp_env.graph`): edge ``e`` carries a message from
``edge_index[0, e]`` (source ``j``, the neighbour) to ``edge_index[1, e]`` (target ``i``,
the receiver); reductions run over the target index. A node without incoming edges gets
zeros (never NaN).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["ShiftedSoftplus", "scatter_mean", "scatter_sum", "segment_softmax", "ssp"]

_LOG2 = math.log(2.0)


def ssp(x: Tensor) -> Tensor:
    r"""Shifted softplus :math:`\mathrm{ssp}(x) = \log(0.5 e^x + 0.5) =
    \mathrm{softplus}(x) - \log 2` (SchNet), computed stably; :math:`\mathrm{ssp}(0) = 0`."""
    return F.softplus(x) - _LOG2


class ShiftedSoftplus(nn.Module):
    """Module form of :func:`ssp`."""

    def forward(self, x: Tensor) -> Tensor:
        return ssp(x)


def scatter_sum(src: Tensor, index: Tensor, num_nodes: int) -> Tensor:
    r""":math:`\mathrm{out}_i = \sum_{e: \mathrm{index}_e = i} \mathrm{src}_e`.

    Shapes:
        - **input:** ``src`` (E, ...), ``index`` (E,) int64 in ``[0, num_nodes)``
        - **output:** (num_nodes, ...)
    """
    out = src.new_zeros((num_nodes, *src.shape[1:]))
    return out.index_add_(0, index, src)


def scatter_mean(src: Tensor, index: Tensor, num_nodes: int) -> Tensor:
    r"""Mean over each target's incoming edges; 0 for a target with none.

    Shapes:
        - **input:** ``src`` (E, ...), ``index`` (E,) int64
        - **output:** (num_nodes, ...)
    """
    total = scatter_sum(src, index, num_nodes)
    count = src.new_zeros(num_nodes).index_add_(0, index, src.new_ones(index.shape[0]))
    return total / count.clamp(min=1.0).view(-1, *([1] * (src.dim() - 1)))


def segment_softmax(src: Tensor, index: Tensor, num_nodes: int) -> Tensor:
    r"""Softmax of edge scores over each target's incoming edges:

    .. math::
        \alpha_e = \frac{\exp(s_e - m_i)}{\sum_{e': \mathrm{index}_{e'} = i}
        \exp(s_{e'} - m_i)}, \qquad m_i = \max_{e: \mathrm{index}_e = i} s_e

    (scatter-max shift for stability; the shift is a constant for the gradient).

    Shapes:
        - **input:** ``src`` (E, H) scores, ``index`` (E,) int64
        - **output:** (E, H), summing to 1 over the edges of each target
    """
    idx = index.view(-1, *([1] * (src.dim() - 1))).expand_as(src)
    peak = src.new_full((num_nodes, *src.shape[1:]), float("-inf"))
    peak = peak.scatter_reduce(0, idx, src.detach(), reduce="amax", include_self=True)
    ex = torch.exp(src - peak[index])
    return ex / scatter_sum(ex, index, num_nodes)[index]
