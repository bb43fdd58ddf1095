"""mrpp_env — a fast PettingZoo environment of lidar disc robots in pymunk worlds.

Public API::

    EnvConfig, RewardConfig        # frozen, validated configuration
    WorldLayout, generate_world    # one world (obstacles, starts, goals) and its generator
    validate_layout, LayoutError   # is a given layout physically possible (reset's check)
    parallel_env, env              # the ParallelEnv and its AEC form
    MRPPParallelEnv                # the env class
    CommGraph, communication_graph, graph_from_observations   # team graph, numpy only
    save_episode_gif               # run a policy for one episode and write an animated GIF
    MRPPTeamEnv                    # the team as one Gymnasium agent (for single-agent RL)

The env is registered with PettingZoo as ``"mrpp/MRPP-v0"``::

    import pettingzoo, mrpp_env
    env = pettingzoo.make("parallel", "mrpp/MRPP-v0", map_type="complex")

and its team view with Gymnasium as ``"mrpp/MRPPTeam-v0"`` (``gymnasium.make``).

This package never imports torch.
"""

from mrpp_env.config import STOP_ACTION, EnvConfig, RewardConfig
from mrpp_env.env import MRPPParallelEnv, env, parallel_env
from mrpp_env.episode import EpisodeMetrics, run_episode, save_episode_gif
from mrpp_env.errors import LayoutError, WorldGenerationError
from mrpp_env.graph import CommGraph, communication_graph, graph_from_observations
from mrpp_env.layout_check import validate_layout
from mrpp_env.registration import ENV_ID, TEAM_ENV_ID, register_envs
from mrpp_env.team_env import MRPPTeamEnv
from mrpp_env.world import WorldLayout, generate_world

__version__ = "0.1.0"

register_envs()

__all__ = [
    "ENV_ID",
    "TEAM_ENV_ID",
    "STOP_ACTION",
    "CommGraph",
    "EnvConfig",
    "EpisodeMetrics",
    "LayoutError",
    "MRPPParallelEnv",
    "MRPPTeamEnv",
    "RewardConfig",
    "WorldGenerationError",
    "WorldLayout",
    "communication_graph",
    "env",
    "generate_world",
    "graph_from_observations",
    "parallel_env",
    "register_envs",
    "run_episode",
    "save_episode_gif",
    "validate_layout",
]
