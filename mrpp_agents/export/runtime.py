""":class:`RobotRuntime`: the stages of an export folder, verified (:mod:`.manifest`) and
run with onnxruntime on the CPU, with the reference loop of a whole team, and
:func:`time_robot_decision`."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mrpp_agents.export.manifest import MANIFEST, read_manifest, read_stage, stage_fields
from mrpp_agents.export.stages import _require
from mrpp_agents.nn.inputs import check_graph, check_local_map


class RobotRuntime:
    """The exported stages of one folder, run with onnxruntime on the CPU.

    Before any model is created, the manifest's layout, every stage path (inside the
    folder) and every stage's SHA-256 are checked (:func:`.manifest.read_manifest`,
    :func:`.manifest.read_stage`); the sessions run the bytes that were verified.

    Args:
        folder: what :func:`~mrpp_agents.export.export_policy` wrote.
        threads: onnxruntime intra-op threads per model (1: one core, as on a robot).

    Raises:
        ExportError: the folder is not a verified export (naming the file and field).
        ImportError: onnxruntime missing (the message names the extra).
    """

    def __init__(self, folder: str | os.PathLike, threads: int = 1) -> None:
        self._load(Path(folder), threads, checked=True)

    @classmethod
    def _unchecked(cls, folder: str | os.PathLike) -> RobotRuntime:
        """A runtime of a folder whose manifest has no passed ``check`` yet (the
        exporter's own check); digests and paths are still verified."""
        runtime = cls.__new__(cls)
        runtime._load(Path(folder), 1, checked=False)
        return runtime

    def _load(self, folder: Path, threads: int, checked: bool) -> None:
        ort = _require("onnxruntime")
        self.folder = folder
        self.manifest = read_manifest(folder, checked)
        stages = self.manifest["stages"]
        fields = stage_fields(folder / MANIFEST, stages, self.manifest["model"]["hops"])
        verified = {f: read_stage(folder, self.manifest, n, f) for f, n in fields.items()}
        options = ort.SessionOptions()
        options.intra_op_num_threads = int(threads)
        options.inter_op_num_threads = 1

        def session(field: str) -> Any:
            return ort.InferenceSession(
                verified[field], options, providers=["CPUExecutionProvider"]
            )

        self._encode = session("stages.encode")
        self._decide = session("stages.decide")
        self._hops = [
            (session(f"stages.hops[{i}].send"), session(f"stages.hops[{i}].receive"))
            for i in range(len(stages["hops"]))
        ]
        self._receive_inputs = [{i.name for i in r.get_inputs()} for _, r in self._hops]

    @property
    def hops(self) -> int:
        return len(self._hops)

    def encode(self, local_map: np.ndarray) -> np.ndarray:
        """(n, C, d, d) float32 maps (``C = model.in_channels``, 3 when absent) -> (n, F)
        features."""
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
        decides.

        Inputs as :meth:`mrpp_agents.nn.PolicyNet.forward` (numpy), checked as it checks
        them (:mod:`mrpp_agents.nn.inputs`: the same ``ValueError`` for the same bad
        input); returns (n, n_actions) float32 logits, (0, n_actions) for no robots.
        """
        local_map = np.asarray(local_map, np.float32)
        edge_index, edge_attr = np.asarray(edge_index), np.asarray(edge_attr, np.float32)
        model = self.manifest["model"]
        check_local_map(torch.from_numpy(local_map), model["map_size"], model.get("in_channels", 3))
        n = local_map.shape[0]
        check_graph(n, torch.as_tensor(edge_index), torch.from_numpy(edge_attr))
        if n == 0:
            return np.zeros((0, model["n_actions"]), np.float32)
        src, dst = edge_index.astype(np.int64)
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
        return np.concatenate([self.decide(h_i) for h_i in h])


def time_robot_decision(runtime: RobotRuntime, neighbours: int = 4, repeats: int = 50) -> float:
    """Median seconds of one robot's decision (:meth:`RobotRuntime.robot_logits`) with
    ``neighbours`` heard at every hop, on random inputs, after a warm-up."""
    model = runtime.manifest["model"]
    rng = np.random.default_rng(0)
    shape = (model.get("in_channels", 3), model["map_size"], model["map_size"])
    local_map = (rng.random(shape) < 0.15).astype(np.float32)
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
