"""Writing an export folder: :func:`export_network` / :func:`export_policy` write the
stages (:mod:`.stages`) and the manifest (:mod:`.manifest`) into a temporary sibling
folder, check them (:func:`check_export`, the package docstring's *Check*) and only then
move them into place (:func:`_publish`), so a failed or interrupted export leaves nothing
loadable at ``out`` (an export already there stays as it was until the new one has
passed).
"""

from __future__ import annotations

import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from mrpp_agents.export.manifest import (
    FORMAT,
    MANIFEST,
    ExportError,
    stage_fields,
    write_manifest,
)
from mrpp_agents.export.runtime import RobotRuntime
from mrpp_agents.export.stages import OPSET, _require, write_stages
from mrpp_agents.nn import PolicyNet

CHECK_ROBOTS = 6
"""Robots of the random team of the export's check."""


@dataclass(frozen=True)
class ExportResult:
    """What :func:`export_policy` wrote: the folder, its files and the check (package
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
    maps = (torch.rand(robots, net.in_channels, d, d, generator=g) < 0.15).float()
    pairs = [(j, i) for i in range(1, robots) for j in range(robots) if j != i]
    keep = torch.rand(len(pairs), generator=g) < min(1.0, 3.0 / max(robots - 1, 1))
    edges = [p for p, k in zip(pairs, keep.tolist()) if k]
    edge_index = torch.tensor(edges, dtype=torch.long).T.reshape(2, -1)
    r = torch.rand(edge_index.shape[1], generator=g) * float(net.r_com)
    theta = (torch.rand(edge_index.shape[1], generator=g) * 2 - 1) * math.pi
    return maps, edge_index, torch.stack([r, theta], dim=1)


def check_export(
    net: PolicyNet, folder: str | os.PathLike, robots: int = CHECK_ROBOTS, seed: int = 0
) -> tuple[float, float]:
    """:class:`RobotRuntime` on ``folder`` (digests verified; its manifest's ``check``
    not required) against ``net`` (eval mode) on a random team of ``robots``:
    (largest |logit difference|, that / max(1, largest |logit|))."""
    maps, edge_index, edge_attr = _random_team(net, robots, seed)
    with torch.no_grad():
        want = net.eval()(maps, edge_index, edge_attr).numpy()
    runtime = RobotRuntime._unchecked(folder)
    got = runtime.team_logits(maps.numpy(), edge_index.numpy(), edge_attr.numpy())
    diff = float(np.abs(got - want).max())
    return diff, diff / max(1.0, float(np.abs(want).max()))


def check_atol(atol: Any) -> float:
    """``atol`` as a float if it is a finite number ≥ 0 (0 is legal: only an exact
    export passes).

    Raises:
        ValueError: naming ``atol`` and the value.
    """
    number = isinstance(atol, (int, float)) and not isinstance(atol, bool)
    if not (number and math.isfinite(atol) and atol >= 0):
        raise ValueError(f"atol must be a finite number >= 0, got {atol!r}")
    return float(atol)


def _is_export(folder: Path) -> bool:
    """A folder an export may replace: a manifest and nothing but ``*.onnx`` files."""
    entries = list(folder.iterdir())
    return any(p.name == MANIFEST for p in entries) and all(
        p.is_file() and not p.is_symlink() and (p.name == MANIFEST or p.suffix == ".onnx")
        for p in entries
    )


def check_out(out: str | os.PathLike) -> Path:
    """``out`` as a path if an export may be written there: new, an empty folder, or an
    earlier export (replaced once the new one has passed its check).

    Raises:
        ValueError: naming ``out``: a file, or a non-empty folder that is not an export.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"out must be a folder, got the file {str(out)!r}")
    if out.is_dir() and any(out.iterdir()) and not _is_export(out):
        raise ValueError(
            f"out {str(out)!r} is a folder with other files than an export's "
            f"({MANIFEST} and *.onnx): choose a new or empty folder"
        )
    return out


def _publish(tmp: Path, out: Path) -> None:
    """Move the checked folder ``tmp`` to ``out``: one rename if ``out`` is new; into an
    existing (empty or earlier-export) folder, which keeps its identity (``.``, a
    mount), file by file with the manifest last, after the earlier manifest and stages
    were removed: at every point ``out`` holds the earlier export, no manifest (not
    loadable), or the new export complete."""
    if not out.exists():
        os.rename(tmp, out)
        return
    (out / MANIFEST).unlink(missing_ok=True)
    for old in out.iterdir():
        old.unlink()
    for new in tmp.iterdir():
        if new.name != MANIFEST:
            os.replace(new, out / new.name)
    os.replace(tmp / MANIFEST, out / MANIFEST)


def export_network(
    net: PolicyNet,
    out: str | os.PathLike,
    atol: float = 1e-5,
    source: dict[str, Any] | None = None,
) -> ExportResult:
    """Write the stage models of ``net`` and their manifest into ``out`` and check them
    (package docstring); ``out`` is written only if the check passes (module docstring).

    Args:
        net: the network (moved to the CPU, eval mode).
        out: a new or empty folder, or an earlier export (:func:`check_out`).
        atol: largest accepted check error (:func:`check_atol`).
        source: the manifest's ``source`` entry (:mod:`.manifest`; all null if None).

    Raises:
        ValueError: a bad ``atol`` or ``out``, before anything is written.
        ExportError: the check's error exceeds ``atol`` (``out`` left as it was).
        ImportError: onnx / onnxruntime missing (the message names the extra).
    """
    atol = check_atol(atol)
    out = check_out(out)
    _require("onnx")
    _require("onnxruntime")
    from mrpp_agents.runs.checkpoint import sha256_file

    target = Path(os.path.abspath(out))  # a name to put the temporary sibling beside
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.export-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        net = net.cpu().eval()
        stages, inputs = write_stages(net, tmp)
        names = stage_fields(tmp / MANIFEST, stages, net.hops).values()
        manifest = {
            "format": FORMAT,
            "model": net.config(),
            "stages": stages,
            "sha256": {name: sha256_file(tmp / name) for name in names},
            "source": {
                "policy": None,
                "run_dir": None,
                "checkpoint": None,
                "checkpoint_sha256": None,
                "config_sha256": None,
                **(source or {}),
            },
            "opset": OPSET,
            "torch": torch.__version__,
            "inputs": inputs,
        }
        write_manifest(tmp, manifest)
        diff, error = check_export(net, tmp, CHECK_ROBOTS)
        if not error <= atol:
            raise ExportError(
                f"{out}: the ONNX stages differ from the network by {error:.3g} (largest "
                f"logit difference {diff:.3g} / max(1, largest |logit|)) > atol={atol:g}; "
                "nothing was written"
            )
        check = {"max_abs_diff": diff, "error": error, "robots": CHECK_ROBOTS, "atol": atol}
        write_manifest(tmp, {**manifest, "check": check})
        _publish(tmp, target)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    files = tuple(sorted(p.name for p in out.iterdir()))
    return ExportResult(out, files, diff, error, CHECK_ROBOTS)


def export_policy(
    policy: str | os.PathLike, out: str | os.PathLike, atol: float = 1e-5
) -> ExportResult:
    """:func:`export_network` of the best checkpoint of run directory (or shipped
    pretrained name) ``policy`` into ``out``; the manifest's ``source`` records the
    run directory and the SHA-256 of its ``best.pt`` and ``config.json``.

    Args:
        policy: a run directory of ``mrpp train`` / ``finetune``, or a pretrained name.
        out: a new or empty folder, or an earlier export, replaced only by an export
            that passed its check.
        atol: largest accepted check error: a finite number ≥ 0.

    Raises:
        ValueError: a bad ``policy``, ``out`` or ``atol`` (checked before loading).
        ExportError: the check failed (``out`` left as it was).
    """
    from mrpp_agents.policies.registry import resolve_run_dir
    from mrpp_agents.runs.checkpoint import BEST_FILE, CONFIG_FILE, load_network, sha256_file

    check_atol(atol)
    check_out(out)
    run = resolve_run_dir(policy, "policy")
    net = load_network(run)  # verifies best.pt against the run's checksums.json
    source = {
        "policy": str(policy),
        "run_dir": str(run.resolve()),
        "checkpoint": BEST_FILE,
        "checkpoint_sha256": sha256_file(run / BEST_FILE),
        "config_sha256": sha256_file(run / CONFIG_FILE),
    }
    return export_network(net, out, atol=atol, source=source)
