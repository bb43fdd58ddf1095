"""The ONNX models of one robot's stages (the package docstring's table): torch modules
wrapping :class:`~mrpp_agents.nn.PolicyNet`'s encode / send / receive / decide, the two
operator symbolics the legacy exporter lacks, and :func:`write_stages`, which writes them
into a folder (weights frozen, eval mode).
"""

from __future__ import annotations

import importlib
import math
import warnings
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from mrpp_agents.export.manifest import ExportError
from mrpp_agents.nn import PolicyNet

OPSET = 18
"""ONNX opset of the exported models."""

EXTRA_HINT = "pip install 'mrpp-geognn[onnx]'"


def _require(module: str) -> Any:
    """``import module``, or an ImportError naming the ``onnx`` extra."""
    try:
        return importlib.import_module(module)
    except ImportError as error:
        raise ImportError(
            f"ONNX export needs {module}, which is not installed: {EXTRA_HINT}", name=module
        ) from error


# ------------------------------------------------------------------ stage modules
class _Encode(nn.Module):
    def __init__(self, net: PolicyNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, local_map: Tensor) -> Tensor:
        return self.net.encode(local_map)


class _Decide(nn.Module):
    def __init__(self, net: PolicyNet) -> None:
        super().__init__()
        self.net = net

    def forward(self, h: Tensor) -> Tensor:
        return self.net.decide(h)


class _Send(nn.Module):
    def __init__(self, layer: nn.Module) -> None:
        super().__init__()
        self.layer = layer

    def forward(self, h: Tensor) -> Tensor:
        return self.layer.send(h)


class _Receive(nn.Module):
    """One robot's update: every heard message is an edge into receiver 0."""

    def __init__(self, layer: nn.Module) -> None:
        super().__init__()
        self.layer = layer

    def forward(self, h: Tensor, messages: Tensor, edge_attr: Tensor) -> Tensor:
        index = torch.zeros(messages.shape[0], dtype=torch.long)
        return self.layer.receive(h, messages, edge_attr, index)


# ------------------------------------------------------------------ symbolics
_REGISTERED = False


def _register_symbolics() -> None:
    """``aten::index_add`` as an adding ``ScatterElements`` and ``aten::sinc`` (package
    docstring, *Choices*); once per process."""
    global _REGISTERED
    if _REGISTERED:
        return
    from torch.onnx import register_custom_op_symbolic, symbolic_helper

    @symbolic_helper.parse_args("v", "i", "v", "v", "none")
    def index_add(g, self, axis, index, source, alpha=None):
        rank = source.type().dim()
        if rank is None:
            raise ExportError("index_add: the source's rank is unknown at export time")
        shape = [1] * rank
        shape[axis] = -1
        idx = g.op("Reshape", index, g.op("Constant", value_t=torch.tensor(shape)))
        idx = g.op("Expand", idx, g.op("Shape", source))
        return g.op("ScatterElements", self, idx, source, axis_i=axis, reduction_s="add")

    def sinc(g, x):
        pi_x = g.op("Mul", x, g.op("Constant", value_t=torch.tensor(math.pi)))
        zero = g.op("Equal", x, g.op("Constant", value_t=torch.tensor(0.0)))
        one = g.op("Constant", value_t=torch.tensor(1.0))
        safe = g.op("Where", zero, one, pi_x)
        return g.op("Where", zero, one, g.op("Div", g.op("Sin", safe), safe))

    register_custom_op_symbolic("aten::index_add", index_add, OPSET)
    register_custom_op_symbolic("aten::sinc", sinc, OPSET)
    _REGISTERED = True


def _export(module: nn.Module, args: tuple, path: Path, names: list[str], dynamic: dict) -> None:
    _require("onnx")
    _register_symbolics()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the legacy exporter's deprecation notice
        torch.onnx.export(
            module,
            args,
            str(path),
            dynamo=False,
            input_names=names[:-1],
            output_names=names[-1:],
            dynamic_axes=dynamic,
            opset_version=OPSET,
        )


def write_stages(net: PolicyNet, folder: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """Write the stage models of ``net`` (eval mode, on the CPU) into ``folder``.

    Returns:
        the manifest's ``stages`` and ``inputs`` entries (:mod:`.manifest`).
    """
    d, f, c = net.map_size, net.features, net.in_channels
    n_dyn = {"local_map": {0: "n"}, "h": {0: "n"}, "message": {0: "n"}, "logits": {0: "n"}}
    with torch.no_grad():
        _export(_Encode(net), (torch.zeros(1, c, d, d),), folder / "encode.onnx",
                ["local_map", "h"], n_dyn)  # fmt: skip
        _export(_Decide(net), (torch.zeros(1, f),), folder / "decide.onnx",
                ["h", "logits"], n_dyn)  # fmt: skip
        hops = []
        for hop, layer in enumerate(net.layers):
            send, receive = f"hop{hop}_send.onnx", f"hop{hop}_receive.onnx"
            _export(_Send(layer), (torch.zeros(1, f),), folder / send, ["h", "message"], n_dyn)
            e = 3
            sample = (torch.zeros(1, f), torch.zeros(e, layer.message_channels),
                      torch.rand(e, 2))  # fmt: skip
            _export(_Receive(layer), sample, folder / receive,
                    ["h", "messages", "edge_attr", "h_out"],
                    {"messages": {0: "E"}, "edge_attr": {0: "E"}})  # fmt: skip
            hops.append({"send": send, "receive": receive,
                         "message_channels": int(layer.message_channels)})  # fmt: skip
    stages = {"encode": "encode.onnx", "hops": hops, "decide": "decide.onnx"}
    inputs = {
        "encode": {"local_map": [1, c, d, d]},
        "send": {"h": [1, f]},
        "receive": {"h": [1, f], "messages": ["E", "M"], "edge_attr": ["E", 2]},
        "decide": {"h": [1, f]},
    }
    return stages, inputs
