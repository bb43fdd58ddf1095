"""mrpp_agents — policies for :mod:`mrpp_env` (CNN, GraphSAGE, MAGAT, g-GNN, GeoGNN).

Not implemented yet: this package only reserves the name. The policies, behaviour
cloning and RL fine-tuning arrive with their own issues; see the README.
"""
