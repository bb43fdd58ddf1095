"""Per-robot runtime: ONNX models of the stages one robot runs, and a reference loop.

``mrpp export --policy RUN --out DIR`` (:func:`export_policy`) writes, for the network
of a run directory (or a shipped pretrained name)::

    DIR/encode.onnx          local_map (n, C, d, d) float32 -> h (n, F)   C = in_channels
    DIR/hop{l}_send.onnx     h (n, F) -> message (n, M)         what a robot broadcasts
    DIR/hop{l}_receive.onnx  h (1, F), messages (E, M), edge_attr (E, 2) -> h (1, F)
    DIR/decide.onnx          h (n, F) -> logits (n, n_actions)
    DIR/manifest.json        the network's config, the files and their SHA-256, the
                             source checkpoint and its SHA-256, the check

for ``l = 0 .. hops-1`` (no hop files for ``"cnn"``). A robot encodes its own map,
then at each hop broadcasts ``send`` of its feature and updates it with ``receive``
from the messages of the ``E`` neighbours it heard and the ``(r, θ)`` of those edges
(``E`` may be 0), and finally decides: the stages of
:meth:`mrpp_agents.nn.PolicyNet.decentralised_forward`, weights frozen (eval mode:
BatchNorm uses its running statistics). A ``receive`` model only lists the inputs its
layer reads (GraphSAGE and MAGAT ignore ``edge_attr``); :class:`RobotRuntime` feeds
what each model asks for.

Verified
    :class:`RobotRuntime` runs nothing before the manifest's layout, every stage path
    (inside the folder) and every stage's SHA-256 are checked (:mod:`.manifest`: what
    that guarantees and against what). An export is written into a temporary sibling
    folder and renamed into place only after its check passed (:mod:`.build`), so a
    failed one leaves nothing at ``DIR``.

Check
    :func:`export_policy` runs :class:`RobotRuntime` (onnxruntime, CPU) on a team of
    random maps and a random communication graph and compares its logits with
    ``PolicyNet.forward`` (torch, eval mode). The error is the largest absolute logit
    difference divided by ``max(1, largest |logit|)``: trained networks carry features
    of a few hundred (the shipped GeoGNN: ~300), where float32's own spacing is ~3e-5,
    so an absolute 1e-5 would reject exact exports. Both figures are in the manifest;
    an error above ``atol`` (default 1e-5; a finite number >= 0) fails the export with
    :class:`ExportError`.

Choices
    The legacy TorchScript exporter (``torch.onnx.export(dynamo=False)``: no extra
    dependency beyond ``onnx``), opset :data:`OPSET` (``ScatterElements`` with
    ``reduction="add"`` and ``"max"``). Two operators get symbolics here:
    ``aten::index_add`` (torch's own maps it to a scatter that keeps one of several
    edges into the same robot, wrong for every robot with two or more neighbours) and
    ``aten::sinc`` (GeoGNN's Bessel bases; no symbolic in torch).

Modules: :mod:`.stages` (the stage models and symbolics), :mod:`.manifest` (the
manifest's layout and checks), :mod:`.runtime` (:class:`RobotRuntime`), :mod:`.build`
(:func:`export_network`, :func:`export_policy`); their public names are re-exported here.

Needs the ``onnx`` extra: ``pip install 'mrpp-geognn[onnx]'`` (onnx, onnxruntime).
"""

from __future__ import annotations

from mrpp_agents.export.build import (
    CHECK_ROBOTS,
    ExportResult,
    _random_team,  # noqa: F401 (the check's team, used by the tests)
    check_atol,
    check_export,
    check_out,
    export_network,
    export_policy,
)
from mrpp_agents.export.manifest import FORMAT, MANIFEST, ExportError, read_manifest
from mrpp_agents.export.runtime import RobotRuntime, time_robot_decision
from mrpp_agents.export.stages import EXTRA_HINT, OPSET

__all__ = [
    "CHECK_ROBOTS",
    "EXTRA_HINT",
    "FORMAT",
    "MANIFEST",
    "OPSET",
    "ExportError",
    "ExportResult",
    "RobotRuntime",
    "check_atol",
    "check_export",
    "check_out",
    "export_network",
    "export_policy",
    "read_manifest",
    "time_robot_decision",
]
