"""Shared helpers and fixtures of the RL fine-tuning tests (tiny teams and budgets:
3 robots, one rollout of 32 team steps, one validation world, so the tests stay fast on a
busy 2-core CPU). The fine-tuning runs are package fixtures shared by the tests that only
read them. Imported by this folder's ``conftest.py`` and test modules."""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv

import mrpp_env
from mrpp_agents.policies.pretrained import pretrained_path
from mrpp_agents.policies.protocol import TorchPolicy
from mrpp_agents.rl import (
    FinetuneConfig,
    TeamGNNPolicy,
    finetune,
    load_bc_weights,
)
from mrpp_agents.runs.checkpoint import load_network
from mrpp_env import STOP_ACTION, MRPPTeamEnv
from mrpp_env.graph import graph_from_observations

# the module, not the function `mrpp_agents.rl.finetune` that shadows it in the package
finetune_module = importlib.import_module("mrpp_agents.rl.finetune")
ROOT = Path(__file__).resolve().parents[3]  # the repository
INIT = "geognn-pretrained"
# A crowded little arena: 8 robots talk to each other (edges) and finish within ~20 steps.
TRACE_ENV = mrpp_env.EnvConfig(
    n_robots=8, n_obstacles=2, arena_size=10.0, max_cycles=40, expert_labels=False
)
TRACE_SEED = 3
TINY_ENV = {"n_robots": 3, "n_obstacles": 4, "max_cycles": 30}


def _tiny(**changes) -> FinetuneConfig:
    """One rollout of 32 team steps, validations at steps 0 and 32 on one world."""
    base = dict(
        timesteps=32,
        n_envs=1,
        n_steps=32,
        batch_size=16,
        n_epochs=1,
        critic_warmup=0,
        env_overrides=TINY_ENV,
        eval_every=32,
        eval_maps=1,
        safety=False,
    )
    return FinetuneConfig(**{**base, **changes})


def _no_seconds(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in row.items() if k != "seconds"} for row in rows]


def _states_equal(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor], prefix: str) -> bool:
    keys = [k for k in a if k.startswith(prefix)]
    assert keys, f"no parameters under {prefix!r}"
    return all(torch.equal(a[k], b[k]) for k in keys)


def _last(out: Path) -> dict:
    """The resume state ``last.pt`` (tensors only)."""
    return torch.load(out / "last.pt", weights_only=True)


def _final_net_state(out: Path) -> dict[str, torch.Tensor]:
    """The actor of ``last.pt`` as a PolicyNet state dict."""
    return _last(out)["model"]


def _final_policy_state(out: Path) -> dict[str, torch.Tensor]:
    return _last(out)["policy"]


def _make_policy(env: MRPPTeamEnv, net_config: dict, **kwargs) -> TeamGNNPolicy:
    return TeamGNNPolicy(
        env.observation_space, env.action_space, lambda _: 1e-4, net_config=net_config, **kwargs
    )


def _robot(agent: str) -> int:
    return int(agent.split("_")[1])


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module", autouse=True)
def one_torch_thread():
    """One intra-op thread: on a busy 2-core machine, 2 threads contend and run ~4x slower."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture(scope="package")
def bc_net():
    return load_network(pretrained_path(INIT))


@pytest.fixture(scope="package")
def bc_state(bc_net) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in bc_net.state_dict().items()}


@dataclass
class Step:
    team_obs: dict[str, np.ndarray]
    live_obs: dict[str, dict]  # the parallel env's observations of env.agents
    actions: dict[str, int]  # TorchPolicy(BC) actions of the live robots
    log_probs: dict[str, np.ndarray]  # log_softmax of the BC logits, per live robot
    edges: int


@pytest.fixture(scope="package")
def trace(bc_net) -> list[Step]:
    """A parallel env and a team env with the same seed, driven by the BC policy in lockstep."""
    team = MRPPTeamEnv(TRACE_ENV)
    par = mrpp_env.parallel_env(TRACE_ENV)
    bc = TorchPolicy(bc_net)
    team_obs, _ = team.reset(seed=TRACE_SEED)
    par_obs, _ = par.reset(seed=TRACE_SEED)
    steps: list[Step] = []
    done = False
    while not done:
        # after a step, par_obs also holds the robots that just finished: keep the live ones
        live = {a: par_obs[a] for a in par.agents}
        graph = graph_from_observations(live, par.possible_agents)
        logits = bc.logits(live, graph)
        log_probs = torch.log_softmax(torch.as_tensor(logits), dim=1).numpy()
        actions = bc(live, {})  # TorchPolicy's own actions: the argmax of those logits
        steps.append(
            Step(
                team_obs,
                live,
                actions,
                {a: log_probs[k] for k, a in enumerate(graph.agents)},
                graph.num_edges,
            )
        )
        team_action = np.full(TRACE_ENV.n_robots, STOP_ACTION, dtype=np.int64)
        for agent, action in actions.items():
            team_action[_robot(agent)] = action
        team_obs, _, terminated, truncated, _ = team.step(team_action)
        par_obs, *_ = par.step(actions)
        done = terminated or truncated
        assert done == (not par.agents)
    return steps


def _ppo(bc_net, load: bool) -> PPO:
    venv = DummyVecEnv([lambda: MRPPTeamEnv(TRACE_ENV)])
    model = PPO(
        TeamGNNPolicy,
        venv,
        n_steps=16,  # keep the rollout buffer small: nothing is learnt here
        batch_size=16,
        policy_kwargs={"net_config": bc_net.config()},
        seed=0,
    )
    if load:
        load_bc_weights(model.policy, bc_net.state_dict())
    return model


@pytest.fixture(scope="package")
def bc_model(bc_net) -> PPO:
    return _ppo(bc_net, load=True)


def _finished_step(trace: list[Step]) -> Step:
    """A step with both finished and live robots, and edges."""
    for step in trace:
        active = step.team_obs["active"]
        if 0 < active.sum() < len(active) - 1 and step.edges > 0:
            return step
    raise AssertionError("the trace has no step with finished robots and edges")


# --------------------------------------------------------------------------- finetune()
E2E = dict(
    timesteps=128,
    n_envs=2,
    n_steps=32,
    batch_size=32,
    critic_warmup=1,
    eval_every=64,
    safety=True,
    # 10 obstacles: on this validation world the safety layer changes the outcome
    env_overrides={"n_robots": 3, "n_obstacles": 10, "max_cycles": 30},
)


@pytest.fixture(scope="package")
def e2e_run(tmp_path_factory) -> tuple[Path, FinetuneConfig, dict]:
    """Two rollouts of 2 teams x 32 steps; validations at steps 0, 64 and 128."""
    out = tmp_path_factory.mktemp("rl") / "ft"
    config = _tiny(**E2E)
    result = finetune(INIT, out, config, progress=False)
    return out, config, result


@pytest.fixture(scope="package")
def runs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("tiny")
    configs = {
        "seed0": _tiny(),
        "seed0-again": _tiny(),
        "seed1": _tiny(seed=1),
        "frozen-encoder": _tiny(freeze_encoder=True),
    }
    out = {}
    for name, config in configs.items():
        out[name] = root / name
        finetune(INIT, out[name], config, progress=False)
    return out


@pytest.fixture(scope="package")
def warmup_run(tmp_path_factory) -> tuple[Path, dict[str, torch.Tensor]]:
    """critic_warmup=1 and exactly one rollout; also the PPO parameters before any update."""
    out = tmp_path_factory.mktemp("warmup") / "ft"
    initial: dict[str, torch.Tensor] = {}
    validate = finetune_module._Run.validate

    def spy(run, model):
        if not initial:  # the step-0 validation runs before the first update
            initial.update({k: v.clone() for k, v in model.policy.state_dict().items()})
        return validate(run, model)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(finetune_module._Run, "validate", spy)
        result = finetune(INIT, out, _tiny(critic_warmup=1), progress=False)
    assert result["timesteps"] == 32 and initial
    return out, initial
