"""Checks of a team's inputs, shared by :class:`~.network.PolicyNet` and the exported
runtime (:class:`mrpp_agents.export.RobotRuntime`), so both refuse the same inputs with
the same message (a ``ValueError`` naming the argument, the expected shape or range, and
what was given).

Graph convention (:mod:`mrpp_env.graph`): ``edge_index`` (2, E) int64 (int32 accepted),
row 0 the source robot ``j``, row 1 the target ``i``, both in ``[0, n)``; ``edge_attr``
(E, 2) ``(r, theta)``; ``E`` may be 0 and so may ``n``.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["check_graph", "check_local_map"]

_INDEX_DTYPES = (torch.int64, torch.int32)
_ROWS = ("sources", "targets")


def check_local_map(local_map: Tensor, map_size: int, channels: int = 3) -> None:
    """``local_map`` is (n, channels, map_size, map_size) for some n ≥ 0 (``channels``:
    the network's ``in_channels``, 3, or 4 with the own-trail channel).

    Raises:
        ValueError: another shape, e.g. ``local_map must have shape (n, 3, 16, 16),
            got (3, 3, 8, 8)``.
    """
    if local_map.dim() != 4 or tuple(local_map.shape[1:]) != (channels, map_size, map_size):
        raise ValueError(
            f"local_map must have shape (n, {channels}, {map_size}, {map_size}), "
            f"got {tuple(local_map.shape)}"
        )


def check_graph(num_nodes: int, edge_index: Tensor, edge_attr: Tensor) -> None:
    """``edge_index`` (2, E) of int64 / int32 robot indices in ``[0, num_nodes)`` and
    ``edge_attr`` (E, 2), one row per edge.

    A negative index is refused (torch would read it from the end: robot ``-1`` is the
    last robot), as is one past the team. Costs one reduction over ``edge_index``.

    Raises:
        ValueError: naming the argument, e.g. ``edge_index[1] (targets) must be robot
            indices in [0, 3), got 5 at edge 1``.
    """
    if edge_index.dim() != 2 or edge_index.shape[0] != 2:
        raise ValueError(f"edge_index must have shape (2, E), got {tuple(edge_index.shape)}")
    if edge_attr.shape != (edge_index.shape[1], 2):
        raise ValueError(
            f"edge_attr must have shape (E, 2) = ({edge_index.shape[1]}, 2), "
            f"got {tuple(edge_attr.shape)}"
        )
    if edge_index.dtype not in _INDEX_DTYPES:
        dtype = str(edge_index.dtype).removeprefix("torch.")
        raise ValueError(f"edge_index must hold int64 (or int32) robot indices, got {dtype}")
    if edge_index.shape[1] == 0:
        return
    bad = (edge_index < 0) | (edge_index >= num_nodes)
    if bool(bad.any()):
        row, edge = (int(i) for i in torch.nonzero(bad)[0])
        raise ValueError(
            f"edge_index[{row}] ({_ROWS[row]}) must be robot indices in [0, {num_nodes}), "
            f"got {int(edge_index[row, edge])} at edge {edge}"
        )
