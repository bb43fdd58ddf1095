"""mrpp_agents — policies for :mod:`mrpp_env`: the expert, CNN, GraphSAGE, MAGAT, g-GNN and
GeoGNN, behaviour cloning (:mod:`.train`), checkpoints (:mod:`.checkpoint`), data
loading (:mod:`.data`) and the paper's safe sequential execution (:mod:`.safety`).

Needs torch (``pip install torch==2.13.0`` for the CPU build, then
``pip install mrpp-geognn[agents]``).
"""

from mrpp_agents.policy import ExpertPolicy, FunctionPolicy, Policy, TorchPolicy
from mrpp_agents.registry import POLICIES, load_policy, make_policy
from mrpp_agents.safety import SafeSequentialPolicy

__all__ = [
    "POLICIES",
    "ExpertPolicy",
    "FunctionPolicy",
    "Policy",
    "SafeSequentialPolicy",
    "TorchPolicy",
    "load_policy",
    "make_policy",
]
