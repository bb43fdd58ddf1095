"""mrpp_agents — policies for :mod:`mrpp_env`: the expert, CNN, GraphSAGE, MAGAT, g-GNN and
GeoGNN, behaviour cloning (:mod:`.train`), checkpoints (:mod:`.checkpoint`), data
loading (:mod:`.data`), the paper's safe sequential execution (:mod:`.safety`),
closed-loop evaluation (:mod:`.evaluate`) and the ``mrpp`` command line (:mod:`.cli`).

Needs torch (``pip install torch==2.13.0`` for the CPU build, then
``pip install mrpp-geognn[agents]``). The names below are imported on first use, so
``import mrpp_agents`` (and the ``mrpp`` script's environment commands) work before
torch is installed; using a torch-backed name then raises an ``ImportError`` that says
what to install.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS: dict[str, str] = {
    "ExpertPolicy": "mrpp_agents.policy",
    "FunctionPolicy": "mrpp_agents.policy",
    "Policy": "mrpp_agents.policy",
    "TeamFunctionPolicy": "mrpp_agents.policy",
    "TorchPolicy": "mrpp_agents.policy",
    "SafeSequentialPolicy": "mrpp_agents.safety",
    "POLICIES": "mrpp_agents.registry",
    "load_policy": "mrpp_agents.registry",
    "make_policy": "mrpp_agents.registry",
    "resolve_policy": "mrpp_agents.registry",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'mrpp_agents' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
