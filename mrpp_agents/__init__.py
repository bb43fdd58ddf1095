"""mrpp_agents — policies for :mod:`mrpp_env` and how they are trained and measured.

Laid out by role (each layer imports only the ones below it; ``.importlinter`` states it):

=====================  ======================================================================
``nn``                 the networks: encoder, interaction layers (CNN, GraphSAGE, MAGAT, g-GNN,
                       GeoGNN), action mapper
``runs``, ``data``     run directories and checkpoints; torch data of the expert data sets
``policies``           the policy protocol, rules, the paper's safe execution, policies by name
``bc``, ``evaluation`` behaviour cloning; closed-loop and offline evaluation
``dagger``, ``rl``,    DAgger; PPO fine-tuning; heads on a frozen encoder; per-robot ONNX
``frozen``, ``export``
``bench``              the harness that regenerates the paper's tables, and the speed benchmarks
``cli``                the ``mrpp`` command line
=====================  ======================================================================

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
    # policies: one protocol, the rules, the safe execution, policies by name
    "ExpertPolicy": "mrpp_agents.policies.protocol",
    "FunctionPolicy": "mrpp_agents.policies.protocol",
    "Policy": "mrpp_agents.policies.protocol",
    "TeamFunctionPolicy": "mrpp_agents.policies.protocol",
    "TorchPolicy": "mrpp_agents.policies.protocol",
    "GreedyPolicy": "mrpp_agents.policies.rules",
    "SafeSequentialPolicy": "mrpp_agents.policies.safety",
    "POLICIES": "mrpp_agents.policies.registry",
    "load_policy": "mrpp_agents.policies.registry",
    "make_policy": "mrpp_agents.policies.registry",
    "resolve_policy": "mrpp_agents.policies.registry",
    # networks
    "PolicyNet": "mrpp_agents.nn",
    # behaviour cloning
    "ModelSpec": "mrpp_agents.bc.config",
    "TrainConfig": "mrpp_agents.bc.config",
    "train": "mrpp_agents.bc.train",
    # closed-loop evaluation
    "EvaluationResult": "mrpp_agents.evaluation.closed_loop",
    "evaluate": "mrpp_agents.evaluation.closed_loop",
    # DAgger and RL fine-tuning (the DAgger loop is mrpp_agents.dagger.dagger: a top-level
    # name "dagger" would shadow the subpackage)
    "DaggerConfig": "mrpp_agents.dagger",
    "FinetuneConfig": "mrpp_agents.rl",
    "finetune": "mrpp_agents.rl",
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
