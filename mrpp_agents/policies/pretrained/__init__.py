"""Pretrained checkpoints shipped with the package (run directories, see
:mod:`mrpp_agents.runs.checkpoint`).

=====================  ==============================================================
name                   checkpoint
=====================  ==============================================================
``cnn-pretrained``     CNN, trained by ``mrpp bench --preset quick`` on ``simple-random``
``geognn-pretrained``  GeoGNN, 2 hops, the same data and budget
=====================  ==============================================================

They are produced (and can be reproduced) with::

    mrpp bench --preset quick --only table1 --out bench/quick
    python benchmarks/ship_pretrained.py bench/quick

which copies the harness's seed-0 runs ``table1/simple-random/{cnn,geognn}/h2/s0``
here and records each copy's ``checksums.json`` (SHA-256 of ``best.pt``, verified on
every load). Each folder's ``test_metrics.json`` holds the test accuracy they reached.
"""

from __future__ import annotations

import json
from pathlib import Path

PRETRAINED_DIR = Path(__file__).resolve().parent
MANIFEST_FILE = "manifest.json"
"""``{name: {"preset": ..., "cell": ...}}``: which harness cell trained each shipped
checkpoint. Plain data, so that the policy layer never imports the harness; a test
checks each ``cell`` against the key the harness's :class:`TrainRecord` spells."""


def _manifest() -> dict[str, dict[str, str]]:
    return json.loads((PRETRAINED_DIR / MANIFEST_FILE).read_text())


PRETRAINED: dict[str, str] = {name: entry["cell"] for name, entry in _manifest().items()}
"""Shipped name → the key (``runs/<key>``) of the harness cell that trained it."""


def pretrained_path(name: str) -> Path:
    """The run directory of a shipped checkpoint; ``ValueError`` if unknown or absent."""
    if name not in PRETRAINED:
        raise ValueError(f"unknown pretrained policy {name!r}; shipped: {sorted(PRETRAINED)}")
    path = PRETRAINED_DIR / name
    if not (path / "best.pt").is_file():
        raise ValueError(
            f"pretrained policy {name!r} is not in this installation ({path} has no best.pt); "
            "build it with benchmarks/ship_pretrained.py"
        )
    return path
