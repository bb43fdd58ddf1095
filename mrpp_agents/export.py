"""Per-robot runtime: ONNX models of the stages one robot runs, and a reference loop.

``mrpp export --policy RUN --out DIR`` (:func:`export_policy`) writes, for the network
of a run directory (or a shipped pretrained name)::

    DIR/encode.onnx          local_map (n, 3, d, d) float32 -> h (n, F)
    DIR/hop{l}_send.onnx     h (n, F) -> message (n, M)         what a robot broadcasts
    DIR/hop{l}_receive.onnx  h (1, F), messages (E, M), edge_attr (E, 2) -> h (1, F)
    DIR/decide.onnx          h (n, F) -> logits (n, n_actions)
    DIR/manifest.json        the network's config, the files, inputs, opset, the check

for ``l = 0 .. hops-1`` (no hop files for ``"cnn"``). A robot encodes its own map,
then at each hop broadcasts ``send`` of its feature and updates it with ``receive``
from the messages of the ``E`` neighbours it heard and the ``(r, θ)`` of those edges
(``E`` may be 0), and finally decides: the stages of
:meth:`mrpp_agents.nn.PolicyNet.decentralised_forward`, weights frozen (eval mode:
BatchNorm uses its running statistics). A ``receive`` model only lists the inputs its
layer reads (GraphSAGE and MAGAT ignore ``edge_attr``); :class:`RobotRuntime` feeds
what each model asks for.

Check
    :func:`export_policy` runs :class:`RobotRuntime` (onnxruntime, CPU) on a team of
    random maps and a random communication graph and compares its logits with
    ``PolicyNet.forward`` (torch, eval mode). The error is the largest absolute logit
    difference divided by ``max(1, largest |logit|)``: trained networks carry features
    of a few hundred (the shipped GeoGNN: ~300), where float32's own spacing is ~3e-5,
    so an absolute 1e-5 would reject exact exports. Both figures are in the manifest;
    an error above ``atol`` (default 1e-5) fails the export with :class:`ExportError`.

Choices
    The legacy TorchScript exporter (``torch.onnx.export(dynamo=False)``: no extra
    dependency beyond ``onnx``), opset :data:`OPSET` (``ScatterElements`` with
    ``reduction="add"`` and ``"max"``). Two operators get symbolics here:
    ``aten::index_add`` (torch's own maps it to a scatter that keeps one of several
    edges into the same robot, wrong for every robot with two or more neighbours) and
    ``aten::sinc`` (GeoGNN's Bessel bases; no symbolic in torch).

Needs the ``onnx`` extra: ``pip install 'mrpp-geognn[onnx]'`` (onnx, onnxruntime).
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from mrpp_agents.nn import PolicyNet

OPSET = 18
"""ONNX opset of the exported models."""

MANIFEST = "manifest.json"
FORMAT = 1
"""Version of :data:`MANIFEST`'s layout."""

EXTRA_HINT = "pip install 'mrpp-geognn[onnx]'"


class ExportError(RuntimeError):
    """The exported models disagree with the network beyond the tolerance."""


def _require(module: str) -> Any:
    import importlib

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
    """``aten::index_add`` as an adding ``ScatterElements`` and ``aten::sinc`` (module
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
    import warnings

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


# ------------------------------------------------------------------ runtime
class RobotRuntime:
    """The exported stages of one folder, run with onnxruntime on the CPU.

    Args:
        folder: what :func:`export_policy` wrote.
        threads: onnxruntime intra-op threads per model (1: one core, as on a robot).
    """

    def __init__(self, folder: str | os.PathLike, threads: int = 1) -> None:
        ort = _require("onnxruntime")
        self.folder = Path(folder)
        self.manifest = json.loads((self.folder / MANIFEST).read_text())
        options = ort.SessionOptions()
        options.intra_op_num_threads = int(threads)
        options.inter_op_num_threads = 1

        def session(name: str) -> Any:
            return ort.InferenceSession(
                str(self.folder / name), options, providers=["CPUExecutionProvider"]
            )

        stages = self.manifest["stages"]
        self._encode = session(stages["encode"])
        self._decide = session(stages["decide"])
        self._hops = [(session(h["send"]), session(h["receive"])) for h in stages["hops"]]
        self._receive_inputs = [{i.name for i in r.get_inputs()} for _, r in self._hops]

    @property
    def hops(self) -> int:
        return len(self._hops)

    def encode(self, local_map: np.ndarray) -> np.ndarray:
        """(n, 3, d, d) float32 maps -> (n, F) features."""
        return self._encode.run(None, {"local_map": np.asarray(local_map, np.float32)})[0]

    def send(self, hop: int, h: np.ndarray) -> np.ndarray:
        """(n, F) -> (n, M): the message each robot broadcasts at ``hop``."""
        return self._hops[hop][0].run(None, {"h": h})[0]

    def receive(
        self, hop: int, h: np.ndarray, messages: np.ndarray, edge_attr: np.ndarray
    ) -> np.ndarray:
        """One robot's new (1, F) feature from its (1, F) feature, the (E, M) messages it
        heard and the (E, 2) ``(r, θ)`` of those edges (E ≥ 0)."""
        feed = {"h": h, "messages": messages, "edge_attr": np.asarray(edge_attr, np.float32)}
        wanted = self._receive_inputs[hop]
        return self._hops[hop][1].run(None, {k: v for k, v in feed.items() if k in wanted})[0]

    def decide(self, h: np.ndarray) -> np.ndarray:
        """(n, F) -> (n, n_actions) logits."""
        return self._decide.run(None, {"h": h})[0]

    def robot_logits(
        self, local_map: np.ndarray, heard: list[tuple[np.ndarray, np.ndarray]]
    ) -> tuple[np.ndarray, list[np.ndarray]]:
        """What one robot computes alone, given what it hears at each hop.

        ``heard[l]`` = (messages (E, M), edge_attr (E, 2)) at hop ``l``; returns its
        (n_actions,) logits and its broadcasts (one (M,) message per hop). Used to time
        the per-robot decision; :meth:`team_logits` is the full exchange."""
        h = self.encode(local_map[None])
        sent = []
        for hop, (messages, edge_attr) in enumerate(heard):
            sent.append(self.send(hop, h)[0])
            h = self.receive(hop, h, messages, edge_attr)
        return self.decide(h)[0], sent

    def team_logits(
        self, local_map: np.ndarray, edge_index: np.ndarray, edge_attr: np.ndarray
    ) -> np.ndarray:
        """The reference loop: every robot encodes its map, at each hop broadcasts and
        then updates from its in-neighbours' messages and those edges' ``(r, θ)``, and
        decides. Inputs as :meth:`mrpp_agents.nn.PolicyNet.forward` (numpy); returns
        (n, n_actions) logits."""
        local_map = np.asarray(local_map, np.float32)
        src, dst = np.asarray(edge_index, np.int64)
        edge_attr = np.asarray(edge_attr, np.float32)
        n = len(local_map)
        inbox = [np.flatnonzero(dst == i) for i in range(n)]
        h = [self.encode(local_map[i : i + 1]) for i in range(n)]
        for hop in range(self.hops):
            outbox = [self.send(hop, h_i) for h_i in h]
            h = [
                self.receive(
                    hop,
                    h[i],
                    np.concatenate([outbox[j] for j in src[inbox[i]]])
                    if len(inbox[i])
                    else np.zeros((0, outbox[i].shape[1]), np.float32),
                    edge_attr[inbox[i]],
                )
                for i in range(n)
            ]
        return np.concatenate([self.decide(h_i) for h_i in h]) if n else np.zeros((0, 0))


# ------------------------------------------------------------------ export
@dataclass(frozen=True)
class ExportResult:
    """What :func:`export_policy` wrote: the folder, its files and the check (module
    docstring, *Check*): the largest absolute logit difference (onnxruntime vs torch),
    that divided by ``max(1, largest |logit|)``, and the robots of the team checked."""

    folder: Path
    files: tuple[str, ...]
    max_abs_diff: float
    error: float
    robots_checked: int


def _random_team(net: PolicyNet, robots: int, seed: int) -> tuple[Tensor, Tensor, Tensor]:
    """Binary-ish random maps and a random directed graph within ``r_com`` (each robot
    0-4 in-neighbours, one robot with none)."""
    g = torch.Generator().manual_seed(seed)
    d = net.map_size
    maps = (torch.rand(robots, 3, d, d, generator=g) < 0.15).float()
    pairs = [(j, i) for i in range(1, robots) for j in range(robots) if j != i]
    keep = torch.rand(len(pairs), generator=g) < min(1.0, 3.0 / max(robots - 1, 1))
    edges = [p for p, k in zip(pairs, keep.tolist()) if k]
    edge_index = torch.tensor(edges, dtype=torch.long).T.reshape(2, -1)
    r = torch.rand(edge_index.shape[1], generator=g) * float(net.r_com)
    theta = (torch.rand(edge_index.shape[1], generator=g) * 2 - 1) * math.pi
    return maps, edge_index, torch.stack([r, theta], dim=1)


def check_export(
    net: PolicyNet, folder: str | os.PathLike, robots: int = 6, seed: int = 0
) -> tuple[float, float]:
    """:class:`RobotRuntime` on ``folder`` against ``net`` (eval mode) on a random team
    of ``robots``: (largest |logit difference|, that / max(1, largest |logit|))."""
    maps, edge_index, edge_attr = _random_team(net, robots, seed)
    with torch.no_grad():
        want = net.eval()(maps, edge_index, edge_attr).numpy()
    got = RobotRuntime(folder).team_logits(maps.numpy(), edge_index.numpy(), edge_attr.numpy())
    diff = float(np.abs(got - want).max())
    return diff, diff / max(1.0, float(np.abs(want).max()))


def export_network(
    net: PolicyNet, out: str | os.PathLike, atol: float = 1e-5, source: str = ""
) -> ExportResult:
    """Write the stage models of ``net`` into ``out`` and check them (module docstring).

    Raises:
        ExportError: the check's difference exceeds ``atol``.
        ImportError: onnx / onnxruntime missing (the message names the extra).
    """
    _require("onnx")
    _require("onnxruntime")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    net = net.cpu().eval()
    d, f = net.map_size, net.features
    n_dyn = {"local_map": {0: "n"}, "h": {0: "n"}, "message": {0: "n"}, "logits": {0: "n"}}
    with torch.no_grad():
        _export(_Encode(net), (torch.zeros(1, 3, d, d),), out / "encode.onnx",
                ["local_map", "h"], n_dyn)  # fmt: skip
        _export(_Decide(net), (torch.zeros(1, f),), out / "decide.onnx", ["h", "logits"], n_dyn)
        hops = []
        for hop, layer in enumerate(net.layers):
            send, receive = f"hop{hop}_send.onnx", f"hop{hop}_receive.onnx"
            _export(_Send(layer), (torch.zeros(1, f),), out / send, ["h", "message"], n_dyn)
            e = 3
            sample = (torch.zeros(1, f), torch.zeros(e, layer.message_channels),
                      torch.rand(e, 2))  # fmt: skip
            _export(_Receive(layer), sample, out / receive, ["h", "messages", "edge_attr", "h_out"],
                    {"messages": {0: "E"}, "edge_attr": {0: "E"}})  # fmt: skip
            hops.append({"send": send, "receive": receive,
                         "message_channels": int(layer.message_channels)})  # fmt: skip
    manifest = {
        "format": FORMAT,
        "source": source,
        "model": net.config(),
        "opset": OPSET,
        "torch": torch.__version__,
        "stages": {"encode": "encode.onnx", "hops": hops, "decide": "decide.onnx"},
        "inputs": {
            "encode": {"local_map": [1, 3, d, d]},
            "send": {"h": [1, f]},
            "receive": {"h": [1, f], "messages": ["E", "M"], "edge_attr": ["E", 2]},
            "decide": {"h": [1, f]},
        },
    }
    (out / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    robots = 6
    diff, error = check_export(net, out, robots)
    manifest["check"] = {"max_abs_diff": diff, "error": error, "robots": robots, "atol": atol}
    (out / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    if not error <= atol:
        raise ExportError(
            f"{out}: the ONNX stages differ from the network by {error:.3g} (largest logit "
            f"difference {diff:.3g} / max(1, largest |logit|)) > atol={atol:g}"
        )
    files = tuple(sorted(p.name for p in out.iterdir()))
    return ExportResult(out, files, diff, error, robots)


def export_policy(
    policy: str | os.PathLike, out: str | os.PathLike, atol: float = 1e-5
) -> ExportResult:
    """:func:`export_network` of the best checkpoint of run directory (or shipped
    pretrained name) ``policy`` into ``out``.

    Args:
        policy: a run directory of ``mrpp train`` / ``finetune``, or a pretrained name.
        out: the folder to write (created; files of the same names are replaced).
        atol: largest accepted |logit difference| of the check.
    """
    from mrpp_agents.checkpoint import load_network
    from mrpp_agents.registry import resolve_run_dir

    run = resolve_run_dir(policy, "policy")
    return export_network(load_network(run), out, atol=atol, source=str(policy))


def time_robot_decision(runtime: RobotRuntime, neighbours: int = 4, repeats: int = 50) -> float:
    """Median seconds of one robot's decision (:meth:`RobotRuntime.robot_logits`) with
    ``neighbours`` heard at every hop, on random inputs, after a warm-up."""
    model = runtime.manifest["model"]
    rng = np.random.default_rng(0)
    local_map = (rng.random((3, model["map_size"], model["map_size"])) < 0.15).astype(np.float32)
    heard = [
        (rng.standard_normal((neighbours, h["message_channels"])).astype(np.float32),
         rng.random((neighbours, 2)).astype(np.float32))
        for h in runtime.manifest["stages"]["hops"]
    ]  # fmt: skip
    runtime.robot_logits(local_map, heard)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        runtime.robot_logits(local_map, heard)
        times.append(time.perf_counter() - start)
    return float(np.median(times))
