"""Reinforcement-learning fine-tuning of behaviour-cloned policies (stable-baselines3).

* :mod:`mrpp_agents.rl.policy` — :class:`TeamGNNPolicy`, an SB3 ``ActorCriticPolicy``
  over :class:`mrpp_env.MRPPTeamEnv` whose actor is the BC :class:`PolicyNet`
  (encoder + interaction layers in :class:`TeamGraphExtractor`, the action mapper in
  :class:`TeamHeads`), with :func:`load_bc_weights` / :func:`export_policy_net` /
  :func:`actor_state_dict`.
* :mod:`mrpp_agents.rl.robot_ppo` — :class:`RobotPPO` / :class:`RobotGNNPolicy`: PPO with
  per-robot rewards, critic and GAE inside the team sample (the default of
  :func:`finetune`, ``advantages="robot"``).
* :mod:`mrpp_agents.rl.finetune` — :func:`finetune` (PPO from a BC run directory, with
  closed-loop validation, best checkpoint, TensorBoard, resume); ``mrpp finetune`` on
  the command line. Its validation and run bookkeeping (with the SB3 callbacks) are
  :mod:`mrpp_agents.rl.validation`.

Needs ``pip install 'mrpp-geognn[rl]'`` (stable-baselines3).
"""

from mrpp_agents.rl.finetune import EVAL_METRICS, FinetuneConfig, finetune, resolve_init
from mrpp_agents.rl.policy import (
    TeamGNNPolicy,
    TeamGraphExtractor,
    TeamHeads,
    actor_state_dict,
    export_policy_net,
    load_bc_weights,
    team_graph,
)
from mrpp_agents.rl.robot_ppo import RobotGNNPolicy, RobotPPO, RobotRolloutBuffer

__all__ = [
    "EVAL_METRICS",
    "FinetuneConfig",
    "RobotGNNPolicy",
    "RobotPPO",
    "RobotRolloutBuffer",
    "TeamGNNPolicy",
    "TeamGraphExtractor",
    "TeamHeads",
    "actor_state_dict",
    "export_policy_net",
    "finetune",
    "load_bc_weights",
    "resolve_init",
    "team_graph",
]
