"""PPO fine-tuning of BC policies (mrpp_agents.rl): the SB3 policy and finetune().

Everything runs on tiny teams and budgets (3 robots, one rollout of 32 team steps, one
validation world) so the file stays fast on a busy 2-core CPU. The fine-tuning runs are
module fixtures shared by the tests that only read them.
"""

from __future__ import annotations

import base64
import csv
import functools
import importlib
import io
import json
import os
import pickle
import runpy
import shutil
import sys
import time
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv

import mrpp_env
from mrpp_agents.checkpoint import CheckpointError, load_network, record_checksums
from mrpp_agents.cli import main
from mrpp_agents.evaluate import evaluation_layouts, run_on_layouts
from mrpp_agents.policy import ExpertPolicy, TorchPolicy
from mrpp_agents.pretrained import pretrained_path
from mrpp_agents.registry import load_policy
from mrpp_agents.rl import (
    FinetuneConfig,
    TeamGNNPolicy,
    export_policy_net,
    finetune,
    load_bc_weights,
    team_graph,
)
from mrpp_agents.rundir import ResumeError
from mrpp_agents.safety import SafeSequentialPolicy
from mrpp_env import STOP_ACTION, MRPPTeamEnv
from mrpp_env.graph import graph_from_observations
from mrpp_env.metrics import summarize

# the module, not the function `mrpp_agents.rl.finetune` that shadows it in the package
finetune_module = importlib.import_module("mrpp_agents.rl.finetune")
ROOT = Path(__file__).resolve().parents[1]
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


@pytest.fixture(scope="module")
def bc_net():
    return load_network(pretrained_path(INIT))


@pytest.fixture(scope="module")
def bc_state(bc_net) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in bc_net.state_dict().items()}


@dataclass
class Step:
    team_obs: dict[str, np.ndarray]
    live_obs: dict[str, dict]  # the parallel env's observations of env.agents
    actions: dict[str, int]  # TorchPolicy(BC) actions of the live robots
    log_probs: dict[str, np.ndarray]  # log_softmax of the BC logits, per live robot
    edges: int


@pytest.fixture(scope="module")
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


@pytest.fixture(scope="module")
def bc_model(bc_net) -> PPO:
    return _ppo(bc_net, load=True)


def _finished_step(trace: list[Step]) -> Step:
    """A step with both finished and live robots, and edges."""
    for step in trace:
        active = step.team_obs["active"]
        if 0 < active.sum() < len(active) - 1 and step.edges > 0:
            return step
    raise AssertionError("the trace has no step with finished robots and edges")


# --------------------------------------------------------------------------- the SB3 policy
def test_trace_is_informative(trace) -> None:
    """The lockstep trace covers edges and finished robots (else the tests below are weak)."""
    assert len(trace) >= 10
    assert sum(s.edges for s in trace) > 50
    assert any(s.team_obs["active"].sum() < TRACE_ENV.n_robots for s in trace)
    for step in trace:  # active flags exactly the parallel env's live robots
        live = [1.0 if f"robot_{i}" in step.live_obs else 0.0 for i in range(TRACE_ENV.n_robots)]
        np.testing.assert_array_equal(step.team_obs["active"], live)


def test_bc_initialised_ppo_acts_like_the_bc_policy(trace, bc_model, bc_state) -> None:
    policy = bc_model.policy
    for t, step in enumerate(trace):
        action, _ = bc_model.predict(step.team_obs, deterministic=True)
        assert action.shape == (TRACE_ENV.n_robots,)
        obs_tensor, _ = policy.obs_to_tensor(step.team_obs)
        with torch.no_grad():
            dist = policy.get_distribution(obs_tensor)
        log_probs = torch.stack([c.logits[0] for c in dist.distribution]).numpy()
        for i in range(TRACE_ENV.n_robots):
            agent = f"robot_{i}"
            if agent in step.actions:
                assert action[i] == step.actions[agent], (t, agent)
                np.testing.assert_allclose(
                    log_probs[i], step.log_probs[agent], atol=1e-4, err_msg=f"{t} {agent}"
                )
            else:
                assert action[i] == STOP_ACTION, (t, agent)
    exported = export_policy_net(policy).state_dict()
    assert list(exported) == list(bc_state)
    for key, value in bc_state.items():
        assert torch.equal(exported[key], value), key


def test_without_bc_weights_the_actions_differ(trace, bc_net, bc_state) -> None:
    model = _ppo(bc_net, load=False)
    differ = 0
    for step in trace[:5]:
        action, _ = model.predict(step.team_obs, deterministic=True)
        differ += sum(int(action[_robot(a)] != b) for a, b in step.actions.items())
    assert differ > 0
    exported = export_policy_net(model.policy).state_dict()
    assert not all(torch.equal(exported[k], v) for k, v in bc_state.items())


def test_a_cnn_checkpoint_without_interaction_layers_works_too(trace) -> None:
    cnn = load_network(pretrained_path("cnn-pretrained"))
    policy = _make_policy(MRPPTeamEnv(TRACE_ENV), cnn.config())
    load_bc_weights(policy, cnn.state_dict())
    bc = TorchPolicy(cnn)
    for step in (trace[0], _finished_step(trace)):
        action, _ = policy.predict(step.team_obs, deterministic=True)
        expected = bc(step.live_obs, {})
        assert {a: int(action[_robot(a)]) for a in expected} == expected


def test_team_graph_matches_graph_from_observations(trace) -> None:
    n = TRACE_ENV.n_robots
    steps = [trace[0], _finished_step(trace)]  # a full team and one with finished robots
    batch = {
        key: torch.as_tensor(np.stack([s.team_obs[key] for s in steps]))
        for key in ("active", "neighbor_mask", "neighbor_offset")
    }
    edge_index, edge_attr = team_graph(
        batch["active"], batch["neighbor_mask"], batch["neighbor_offset"]
    )
    assert edge_index.dtype == torch.int64 and edge_attr.dtype == torch.float32
    assert edge_index.shape[0] == 2 and edge_attr.shape == (edge_index.shape[1], 2)
    source, target = edge_index.numpy()
    np.testing.assert_array_equal(source // n, target // n)  # no edge crosses teams
    for b, step in enumerate(steps):
        graph = graph_from_observations(step.live_obs, [f"robot_{i}" for i in range(n)])
        assert graph.num_edges > 0
        ids = graph.node_ids
        expected = {
            (int(ids[s]), int(ids[t])): graph.edge_attr[e]
            for e, (s, t) in enumerate(graph.edge_index.T)
        }
        mine = source // n == b
        got = {
            (int(s % n), int(t % n)): edge_attr[e].numpy()
            for e, s, t in zip(np.flatnonzero(mine), source[mine], target[mine])
        }
        assert set(got) == set(expected)
        assert all(step.team_obs["active"][i] == 1.0 for edge in got for i in edge)
        for edge, attr in expected.items():
            np.testing.assert_allclose(got[edge], attr, atol=1e-5, err_msg=str(edge))

    # Junk in a finished robot's mask row/column does not create edges: only live robots link.
    finished = np.flatnonzero(steps[1].team_obs["active"] == 0)
    mask = batch["neighbor_mask"].clone()
    mask[1, finished, :] = 1.0
    mask[1, :, finished] = 1.0
    junk_index, junk_attr = team_graph(batch["active"], mask, batch["neighbor_offset"])
    assert torch.equal(junk_index, edge_index) and torch.equal(junk_attr, edge_attr)


def test_finished_robots_are_pinned_to_stop(trace, bc_model) -> None:
    policy = bc_model.policy
    step = _finished_step(trace)
    active = step.team_obs["active"]
    finished, live = np.flatnonzero(active == 0), np.flatnonzero(active == 1)
    obs, _ = policy.obs_to_tensor(step.team_obs)
    with torch.no_grad():
        dist = policy.get_distribution(obs)
    components = dist.distribution
    stop = torch.tensor([STOP_ACTION])
    for i in finished:
        assert components[i].probs[0, STOP_ACTION].item() == 1.0
        assert components[i].probs[0].sum().item() == 1.0
        assert components[i].entropy().item() == 0.0
        assert components[i].log_prob(stop).item() == 0.0
    for i in live:
        assert components[i].entropy().item() > 0.0

    torch.manual_seed(0)
    with torch.no_grad():
        samples = torch.cat([dist.get_actions(deterministic=False) for _ in range(50)])
        assert (samples[:, finished] == STOP_ACTION).all()
        assert (samples[:, live] != STOP_ACTION).any()  # the live robots really sample
        # a finished robot adds log-probability 0 and entropy 0 to the joint distribution
        joint = dist.log_prob(samples[:1])
        live_sum = sum(components[i].log_prob(samples[:1, i]) for i in live)
        torch.testing.assert_close(joint, live_sum)
        live_entropy = sum(components[i].entropy() for i in live)
        torch.testing.assert_close(dist.entropy(), live_entropy)
        _, log_prob, entropy = policy.evaluate_actions(obs, samples[:1])
        torch.testing.assert_close(log_prob, joint)
        torch.testing.assert_close(entropy, live_entropy)

        # junk in a finished robot's rows never reaches the live robots' logits
        junk = {k: v.clone() for k, v in obs.items()}
        junk["local_map"][0, finished] = torch.rand_like(junk["local_map"][0, finished])
        junk["neighbor_mask"][0, :, finished] = 1.0
        junk["neighbor_offset"][0, :, finished] = 1.0
        dist_junk = policy.get_distribution(junk)
    for i in range(len(components)):
        torch.testing.assert_close(dist_junk.distribution[i].logits, components[i].logits)


def test_critic_does_not_backpropagate_into_the_actor(trace, bc_net) -> None:
    env = MRPPTeamEnv(TRACE_ENV)
    policy = _make_policy(env, bc_net.config(), freeze_encoder=False)
    load_bc_weights(policy, bc_net.state_dict())
    policy.set_training_mode(True)
    step = _finished_step(trace)
    obs, _ = policy.obs_to_tensor(step.team_obs)
    extractor = policy.features_extractor
    actor = {
        "encoder": extractor.encoder,
        "layers": extractor.layers,
        "mapper": policy.mlp_extractor.mapper,
    }

    def grads(module) -> list[torch.Tensor | None]:
        return [p.grad for p in module.parameters()]

    policy.predict_values(obs).sum().backward()
    for name, module in actor.items():
        assert all(g is None or not g.any() for g in grads(module)), name
    critic = [*policy.mlp_extractor.critic.parameters(), *policy.value_net.parameters()]
    assert all(p.grad is not None for p in critic)
    assert any(p.grad.any() for p in critic)

    # control: the actor's log-probability does reach every actor part
    policy.zero_grad(set_to_none=True)
    actions = torch.as_tensor(np.full((1, TRACE_ENV.n_robots), 2))
    _, log_prob, _ = policy.evaluate_actions(obs, actions)
    log_prob.sum().backward()
    for name, module in actor.items():
        assert any(g is not None and g.any() for g in grads(module)), name


def test_freeze_encoder_leaves_it_out_of_the_optimizer(bc_net) -> None:
    env = MRPPTeamEnv(TRACE_ENV)
    frozen = _make_policy(env, bc_net.config())
    encoder = {id(p) for p in frozen.features_extractor.encoder.parameters()}
    optimised = {id(p) for g in frozen.optimizer.param_groups for p in g["params"]}
    assert encoder and not encoder & optimised
    assert {id(p) for p in frozen.mlp_extractor.mapper.parameters()} <= optimised
    trained = _make_policy(env, bc_net.config(), freeze_encoder=False)
    optimised = {id(p) for g in trained.optimizer.param_groups for p in g["params"]}
    assert {id(p) for p in trained.features_extractor.encoder.parameters()} <= optimised
    # the encoder stays in eval mode (BatchNorm on its BC statistics) when training
    trained.set_training_mode(True)
    assert not trained.features_extractor.encoder.training
    assert trained.mlp_extractor.training


def _wrong_shape(state: dict) -> dict:
    key = next(k for k in state if k.startswith("mapper.") and k.endswith("weight"))
    return {**state, key: torch.zeros(*state[key].shape[:-1], state[key].shape[-1] + 1)}


@pytest.mark.parametrize(
    "case",
    [
        ("extra key", lambda s: {**s, "head.weight": torch.zeros(3)}, "outside"),
        ("wrong shape", _wrong_shape, "mapper"),
        (
            "missing key",
            lambda s: {k: v for k, v in s.items() if k != "layers.0.lin_in.bias"},
            "layers",
        ),
        (
            "cnn checkpoint",
            lambda s: load_network(pretrained_path("cnn-pretrained")).state_dict(),
            "layers",
        ),
    ],
    ids=lambda c: c[0],
)
def test_load_bc_weights_rejects_a_wrong_state_dict(case, bc_net) -> None:
    _, change, match = case
    policy = _make_policy(MRPPTeamEnv(TRACE_ENV), bc_net.config())
    with pytest.raises(ValueError, match=match):
        load_bc_weights(policy, change(dict(bc_net.state_dict())))


def test_the_policy_rejects_a_foreign_space(bc_net) -> None:
    env = MRPPTeamEnv(TRACE_ENV)
    par = mrpp_env.parallel_env(TRACE_ENV)
    agent = par.possible_agents[0]
    with pytest.raises(ValueError, match="MRPPTeamEnv"):
        TeamGNNPolicy(
            par.observation_space(agent), env.action_space, lambda _: 1e-4, bc_net.config()
        )
    with pytest.raises(ValueError, match="action_space"):
        TeamGNNPolicy(
            env.observation_space, par.action_space(agent), lambda _: 1e-4, bc_net.config()
        )


# --------------------------------------------------------------------------- FinetuneConfig
@pytest.mark.parametrize(
    "field, value, named",
    [
        ("learning_rate", -1.0, "learning_rate"),
        ("learning_rate", float("nan"), "learning_rate"),
        ("n_envs", 0, "n_envs"),
        ("n_steps", 1.5, "n_steps"),
        ("batch_size", True, "batch_size"),
        ("gamma", 1.5, "gamma"),
        ("gae_lambda", 0.0, "gae_lambda"),
        ("target_kl", 0.0, "target_kl"),
        ("ent_coef", -0.1, "ent_coef"),
        ("critic_warmup", -1, "critic_warmup"),
        ("eval_maps", 0, "eval_maps"),
        ("team_reward", "x", "team_reward"),
        ("map_type", "maze", "map_type"),
        ("env_overrides", {"n_robots": 0}, "n_robots"),
        ("env_overrides", {"no_such_field": 1}, "no_such_field"),
    ],
)
def test_finetune_config_validation(field, value, named) -> None:
    with pytest.raises(ValueError, match=named):
        FinetuneConfig(**{field: value})


@pytest.mark.parametrize(
    "changes, named",
    [
        ({"batch_size": 1}, "batch_size"),  # SB3's PPO asserts batch_size > 1
        ({"n_envs": 1, "n_steps": 1}, "n_steps"),  # SB3 asserts n_steps * n_envs > 1
        ({"value_hidden": ()}, "value_hidden"),
        ({"value_hidden": (0,)}, "value_hidden"),
    ],
)
def test_finetune_config_rejects_what_ppo_cannot_build(changes, named) -> None:
    """Settings PPO cannot build are rejected by the config, naming the field (not by an
    SB3 AssertionError deep inside finetune())."""
    with pytest.raises(ValueError, match=named):
        FinetuneConfig(**changes)


def test_finetune_config_json_round_trip() -> None:
    config = _tiny(value_hidden=[32, 16], target_kl=None, team_reward="mean")
    assert config.value_hidden == (32, 16)
    assert FinetuneConfig.from_json(json.loads(json.dumps(asdict(config)))) == config
    env = config.env_config()
    assert env.n_robots == 3 and env.map_type == "complex" and env.expert_labels is False


def test_env_overrides_are_immutable_and_round_trip() -> None:
    config = _tiny(env_overrides={"n_robots": 3, "obstacle_lengths": [1.0, 2.0]})
    assert config.env_overrides == (("n_robots", 3), ("obstacle_lengths", (1.0, 2.0)))
    assert config == _tiny(env_overrides=(("obstacle_lengths", (1.0, 2.0)), ("n_robots", 3)))
    assert hash(config) == hash(
        _tiny(env_overrides={"obstacle_lengths": (1.0, 2.0), "n_robots": 3})
    )
    stored = json.loads(json.dumps(config.to_json()))
    assert stored["env_overrides"] == {"n_robots": 3, "obstacle_lengths": [1.0, 2.0]}
    assert FinetuneConfig.from_json(stored) == config
    assert config.env_config().obstacle_lengths == (1.0, 2.0)
    with pytest.raises(TypeError):
        config.env_overrides["n_robots"] = 5  # a tuple: nothing to mutate in place
    with pytest.raises(ValueError, match="env_overrides"):
        FinetuneConfig(env_overrides=[("n_robots",)])
    with pytest.raises(ValueError, match="distinct"):
        FinetuneConfig(env_overrides=[("n_robots", 3), ("n_robots", 4)])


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


@pytest.fixture(scope="module")
def e2e_run(tmp_path_factory) -> tuple[Path, FinetuneConfig, dict]:
    """Two rollouts of 2 teams x 32 steps; validations at steps 0, 64 and 128."""
    out = tmp_path_factory.mktemp("rl") / "ft"
    config = _tiny(**E2E)
    result = finetune(INIT, out, config, progress=False)
    return out, config, result


def test_finetune_writes_a_run_directory(e2e_run, bc_net) -> None:
    out, config, result = e2e_run
    assert result["out"] == str(out) and result["timesteps"] == 128
    rows = result["evaluations"]
    assert [r["timesteps"] for r in rows] == [0, 64, 128]
    assert result["baseline"] == rows[0] and result["final"] == rows[-1]
    assert result["best"] in rows and rows[0]["best"] is True
    for row in rows:
        assert 0.0 <= row["success_rate_ci_low"] <= row["success_rate"] <= 1.0
        assert row["success_rate"] <= row["success_rate_ci_high"] <= 1.0
    for name in (
        "config.json",
        "best.pt",
        "last.pt",
        "checksums.json",
        "eval.csv",
        "progress.json",
    ):
        assert (out / name).is_file(), name

    stored = json.loads((out / "config.json").read_text())
    assert stored["format"] == "mrpp-geognn-run-v1"
    assert stored["model"] == bc_net.config()
    assert stored["training"]["init"] == INIT
    assert FinetuneConfig.from_json(stored["training"]["finetune"]) == config

    progress = json.loads((out / "progress.json").read_text())
    assert progress["finished"] is True and progress["timesteps"] == 128
    assert progress["evaluations"] == rows and progress["best"] == result["best"]
    with (out / "eval.csv").open() as f:
        table = list(csv.DictReader(f))
    assert [int(r["timesteps"]) for r in table] == [0, 64, 128]
    assert [float(r["success_rate"]) for r in table] == [r["success_rate"] for r in rows]

    assert _last(out)["num_timesteps"] == 128 and not (out / "ppo_last.zip").exists()
    policy = load_policy(out)
    assert isinstance(policy, TorchPolicy)
    best = torch.load(out / "best.pt", weights_only=True)
    assert list(best) == list(bc_net.state_dict())
    for key, value in policy.net.state_dict().items():
        assert torch.equal(value, best[key]), key


def test_baseline_row_is_the_bc_policy(e2e_run, bc_net) -> None:
    _, config, result = e2e_run
    env_config = config.env_config()
    layouts = evaluation_layouts(env_config, config.eval_maps, config.eval_seed)
    records = run_on_layouts(
        SafeSequentialPolicy(TorchPolicy(bc_net), env_config), env_config, layouts
    )
    summary = summarize(records, seed=config.eval_seed)
    unsafe = summarize(
        run_on_layouts(TorchPolicy(bc_net), env_config, layouts), seed=config.eval_seed
    )
    assert unsafe["success_rate"]["value"] != summary["success_rate"]["value"]  # it matters
    baseline = result["baseline"]
    assert baseline["timesteps"] == 0
    for name in ("success_rate", "flowtime_increase_success", "makespan"):
        assert baseline[name] == summary[name]["value"], name
        assert baseline[f"{name}_ci_low"] == summary[name]["ci_low"], name
        assert baseline[f"{name}_ci_high"] == summary[name]["ci_high"], name


def test_mrpp_evaluate_loads_the_run(e2e_run, tmp_path, monkeypatch, capsys) -> None:
    out, _, _ = e2e_run
    # `mrpp evaluate` has no team-size flags: shrink its default world (15 robots, 30
    # obstacles) so one map takes a second, not twenty
    small = functools.partial(mrpp_env.EnvConfig, **TINY_ENV)
    monkeypatch.setattr(finetune_module.mrpp_env, "EnvConfig", small)
    report = tmp_path / "ev"
    code = main(["evaluate", "--policy", str(out), "--maps", "1", "--out", str(report)])
    assert code == 0
    assert "success_rate" in capsys.readouterr().out
    evaluation = json.loads((report / "evaluation.json").read_text())
    assert evaluation["policy"] == str(out) and evaluation["maps"] == 1
    assert len(evaluation["per_map"][0]["reached"]) == TINY_ENV["n_robots"]


# The tiny runs: one rollout of 32 steps of one team.
@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("tiny")
    configs = {
        "seed0": _tiny(),
        "seed0-again": _tiny(),
        "seed1": _tiny(seed=1),
        "train-encoder": _tiny(freeze_encoder=False),
    }
    out = {}
    for name, config in configs.items():
        out[name] = root / name
        finetune(INIT, out[name], config, progress=False)
    return out


def test_same_seed_same_run_other_seed_other_run(runs) -> None:
    a, b, c = runs["seed0"], runs["seed0-again"], runs["seed1"]
    best_a = torch.load(a / "best.pt", weights_only=True)
    best_b = torch.load(b / "best.pt", weights_only=True)
    assert all(torch.equal(best_a[k], best_b[k]) for k in best_a)
    rows_a = json.loads((a / "progress.json").read_text())["evaluations"]
    rows_b = json.loads((b / "progress.json").read_text())["evaluations"]
    assert _no_seconds(rows_a) == _no_seconds(rows_b)
    final_a, final_b, final_c = (_final_policy_state(p) for p in (a, b, c))
    assert list(final_a) == list(final_b)
    for key in final_a:
        assert torch.equal(final_a[key], final_b[key]), key
    assert not all(torch.equal(final_a[k], final_c[k]) for k in final_a)


def test_freeze_encoder(runs, bc_state) -> None:
    frozen = _final_net_state(runs["seed0"])
    assert _states_equal(frozen, bc_state, "encoder.")  # weights and BatchNorm statistics
    assert not _states_equal(frozen, bc_state, "layers.")
    assert not _states_equal(frozen, bc_state, "mapper.")

    trained = _final_net_state(runs["train-encoder"])
    assert not _states_equal(trained, bc_state, "encoder.")
    buffers = [k for k in bc_state if "running_" in k or "num_batches" in k]
    assert buffers and all(torch.equal(trained[k], bc_state[k]) for k in buffers)


@pytest.fixture(scope="module")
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


def test_critic_warmup_trains_only_the_critic(warmup_run, bc_state) -> None:
    out, initial = warmup_run
    final = _final_policy_state(out)
    assert _states_equal(final, initial, "features_extractor.")
    assert _states_equal(final, initial, "mlp_extractor.mapper.")
    # the critic that learns: RobotPPO's per-robot critic, or the team critic of plain PPO
    if any(k.startswith("robot_critic.") for k in final):
        assert not _states_equal(final, initial, "robot_critic.")
    else:
        assert not _states_equal(final, initial, "mlp_extractor.critic.")
        assert not _states_equal(final, initial, "value_net.")
    actor = _final_net_state(out)
    assert all(torch.equal(actor[k], v) for k, v in bc_state.items())


def test_resume_continues_the_run(warmup_run, tmp_path, bc_state, capsys) -> None:
    out = tmp_path / "ft"
    shutil.copytree(warmup_run[0], out)
    before = json.loads((out / "progress.json").read_text())["evaluations"]

    result = finetune(INIT, out, None, resume=True, timesteps=64, progress=False)
    assert result["timesteps"] == 64
    rows = result["evaluations"]
    assert [r["timesteps"] for r in rows] == [0, 32, 64]
    assert rows[:2] == before
    assert result["final"]["timesteps"] == 64
    stored = json.loads((out / "config.json").read_text())["training"]["finetune"]
    assert stored["timesteps"] == 64
    progress = json.loads((out / "progress.json").read_text())
    assert progress["finished"] is True and progress["timesteps"] == 64
    with (out / "eval.csv").open() as f:
        assert [int(r["timesteps"]) for r in csv.DictReader(f)] == [0, 32, 64]
    # the warm-up is over: the second rollout trains the actor
    actor = _final_net_state(out)
    assert not all(torch.equal(actor[k], v) for k, v in bc_state.items())

    capsys.readouterr()
    code = main(["finetune", "--init", INIT, "--out", str(out), "--resume", "--timesteps", "96"])
    assert code == 0
    text = capsys.readouterr().out  # a "validation @ 96 steps" line, then the JSON summary
    printed = json.loads(text[text.index("{") :])
    assert printed["timesteps"] == 96 and printed["final"]["timesteps"] == 96
    progress = json.loads((out / "progress.json").read_text())
    assert progress["timesteps"] == 96 and progress["finished"] is True
    assert [r["timesteps"] for r in progress["evaluations"]] == [0, 32, 64, 96]
    assert _last(out)["num_timesteps"] == 96


def test_resume_is_reproducible(warmup_run, tmp_path) -> None:
    """Two resumes of the same checkpoint (one passing the stored config) agree exactly."""
    outs = [tmp_path / "a", tmp_path / "b"]
    for out in outs:
        shutil.copytree(warmup_run[0], out)
    first = finetune(INIT, outs[0], None, resume=True, timesteps=64, progress=False)
    stored = _tiny(critic_warmup=1)
    second = finetune(INIT, outs[1], stored, resume=True, timesteps=64, progress=False)
    assert _no_seconds(first["evaluations"]) == _no_seconds(second["evaluations"])
    state_a, state_b = (_final_policy_state(out) for out in outs)
    assert all(torch.equal(state_a[k], state_b[k]) for k in state_a)


def test_finetune_refuses_to_overwrite_or_resume_nothing(e2e_run, tmp_path, capsys) -> None:
    existing = tmp_path / "existing"
    existing.mkdir()
    shutil.copy(e2e_run[0] / "config.json", existing / "config.json")
    config_text = (existing / "config.json").read_text()
    with pytest.raises(ValueError, match="already holds a run"):
        finetune(INIT, existing, _tiny(), progress=False)
    assert (existing / "config.json").read_text() == config_text
    assert sorted(p.name for p in existing.iterdir()) == ["config.json"]

    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match="nothing to resume"):
        finetune(INIT, empty, resume=True, progress=False)
    with pytest.raises(ValueError, match="nothing to resume"):
        finetune(INIT, tmp_path / "missing", resume=True, progress=False)
    with pytest.raises(ValueError, match="init"):
        finetune(tmp_path / "no-such-run", tmp_path / "x", _tiny(), progress=False)

    capsys.readouterr()
    assert main(["finetune", "--init", INIT, "--out", str(existing), "--timesteps", "32"]) == 2
    assert "already holds a run" in capsys.readouterr().err


def test_resume_with_a_different_config_is_refused(e2e_run, tmp_path) -> None:
    """A resume refuses what it cannot honour, naming the setting and both values, and
    leaves config.json as it was (the reporter's ``--resume --lr 0.5``)."""
    out = tmp_path / "ft"
    shutil.copytree(e2e_run[0], out)
    before = (out / "config.json").read_text()
    message = r"cannot change learning_rate \(stored 0.0002, given 0.5\)"
    with pytest.raises(ResumeError, match=message):
        finetune(INIT, out, _tiny(**{**E2E, "learning_rate": 0.5}), resume=True, progress=False)
    with pytest.raises(ResumeError, match=message):
        finetune(INIT, out, {"learning_rate": 0.5}, resume=True, timesteps=192, progress=False)
    with pytest.raises(ResumeError, match="no field"):
        finetune(INIT, out, {"lr": 0.5}, resume=True, progress=False)
    with pytest.raises(ResumeError, match="another network"):
        finetune("cnn-pretrained", out, resume=True, progress=False)
    assert (out / "config.json").read_text() == before


def test_resume_records_what_it_changed(e2e_run, tmp_path) -> None:
    """The honoured change (a new timesteps total, as a mapping: what a CLI passes for
    the flags given) is applied and recorded in config.json's "resumes"."""
    out = tmp_path / "ft"
    shutil.copytree(e2e_run[0], out)
    result = finetune(INIT, out, {"timesteps": 192}, resume=True, progress=False)
    assert result["timesteps"] == 192
    stored = json.loads((out / "config.json").read_text())
    assert stored["training"]["finetune"]["timesteps"] == 192
    assert stored["training"]["finetune"]["learning_rate"] == E2E.get("learning_rate", 2e-4)
    assert stored["resumes"] == [{"at": {"timesteps": 128}, "changed": {"timesteps": [128, 192]}}]
    finetune(INIT, out, None, resume=True, progress=False)  # nothing to do, nothing changed
    stored = json.loads((out / "config.json").read_text())
    assert stored["resumes"][-1] == {"at": {"timesteps": 192}, "changed": {}}


# --------------------------------------------------------------------------- loading runs no code
class _Payload:
    """Unpickling this creates the directory ``marker`` (proof that code ran)."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


def _sb3_archive(path: Path, marker: Path) -> None:
    """A stable-baselines3-style archive whose ``data`` holds a serialized object, as
    ``PPO.load`` deserialises (it ran code with the old resume path)."""
    blob = base64.b64encode(pickle.dumps(_Payload(marker))).decode()
    data = {"policy_class": {":type:": "<class 'type'>", ":serialized:": blob}}
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("data", json.dumps(data))
        archive.writestr("_stable_baselines3_version", "2.9.2")


def test_resume_refuses_a_malicious_archive_and_runs_nothing(e2e_run, tmp_path, capsys) -> None:
    out, marker = tmp_path / "ft", tmp_path / "code-ran"
    shutil.copytree(e2e_run[0], out)
    (out / "last.pt").unlink()
    _sb3_archive(out / "ppo_last.zip", marker)
    with pytest.raises(CheckpointError, match=r"ppo_last.zip: refused .*pickled objects"):
        finetune(INIT, out, resume=True, progress=False)
    capsys.readouterr()
    assert main(["finetune", "--init", INIT, "--out", str(out), "--resume"]) == 2
    assert "ppo_last.zip: refused" in capsys.readouterr().err
    assert not marker.exists()


def test_resume_refuses_a_malicious_last_pt_and_runs_nothing(e2e_run, tmp_path) -> None:
    out, marker = tmp_path / "ft", tmp_path / "code-ran"
    shutil.copytree(e2e_run[0], out)
    torch.save({"policy": _Payload(marker)}, out / "last.pt")
    with pytest.raises(CheckpointError, match=r"last.pt: checksum mismatch"):
        finetune(INIT, out, resume=True, progress=False)
    record_checksums(out, ["last.pt"])  # an attacker who also rewrites checksums.json
    with pytest.raises(CheckpointError, match=r"last.pt: refused — the file holds pickled"):
        finetune(INIT, out, resume=True, progress=False)
    assert not marker.exists()


# --------------------------------------------------------------------------- progress
def test_the_training_bar_leaves_validation_out_of_its_rate() -> None:
    bar = finetune_module._TrainingBar(1000, 0, True, file=io.StringIO(), mininterval=0)
    bar.update(10)
    with bar.paused():
        time.sleep(1.0)  # a validation
    bar.update(10)
    stats = bar.bar.format_dict
    bar.close()
    assert stats["elapsed"] < 0.5
    assert stats["rate"] > 100  # 20 steps in well under a second, not 20 per second


def test_validation_progress_moves_every_team_step() -> None:
    class Bar:
        def __init__(self) -> None:
            self.updates: list[int] = []
            self.postfix = ""

        def update(self, n: int) -> None:
            self.updates.append(n)

        def set_postfix_str(self, text: str, refresh: bool = True) -> None:
            self.postfix = text

    config = mrpp_env.EnvConfig(**TINY_ENV)
    layouts = evaluation_layouts(config, 2, seed=1)
    bar = Bar()
    ticking = finetune_module._Ticking(ExpertPolicy(), bar, config.max_cycles, len(layouts))
    records = run_on_layouts(ticking, config, layouts)
    ticking.close()
    plain = run_on_layouts(ExpertPolicy(), config, layouts)
    assert [r.steps for r in records] == [r.steps for r in plain]
    assert [r.path_length.tolist() for r in records] == [r.path_length.tolist() for r in plain]
    assert bar.updates.count(1) >= sum(r.steps for r in records)
    assert sum(bar.updates) == len(layouts) * config.max_cycles
    assert bar.postfix == "map 2/2"


def test_finetune_shows_validation_progress(tmp_path, capsys) -> None:
    finetune(INIT, tmp_path / "ft", _tiny(), progress=True)
    err = capsys.readouterr().err
    assert "validate @ 0" in err and "map 1/1" in err and "finetune" in err


# --------------------------------------------------------------------------- the example
def test_finetune_example_runs(tmp_path, monkeypatch, capsys) -> None:
    out = tmp_path / "example"
    argv = ["--timesteps", "32", "--robots", "3", "--obstacles", "4", "--eval-maps", "1"]
    argv += ["--n-envs", "1", "--n-steps", "32", "--out", str(out)]
    monkeypatch.setattr(sys, "argv", ["finetune_ppo.py", *argv])
    runpy.run_path(str(ROOT / "examples" / "finetune_ppo.py"), run_name="__main__")
    text = capsys.readouterr().out
    assert "BC" in text and "fine-tuned" in text and "success" in text
    assert (out / "best.pt").is_file() and (out / "last.pt").is_file()


# --------------------------------------------------------------------------- known bugs
def test_a_start_interrupted_in_its_first_validation_can_be_resumed(tmp_path, monkeypatch) -> None:
    """The model is saved before the first (slow) validation: a start that is
    interrupted there leaves a resumable run, not a stuck directory."""
    out = tmp_path / "ft"

    def crash(run, model):
        raise KeyboardInterrupt  # e.g. Ctrl-C during the first validation

    with monkeypatch.context() as patch:
        patch.setattr(finetune_module._Run, "validate", crash)
        with pytest.raises(KeyboardInterrupt):
            finetune(INIT, out, _tiny(), progress=False)
    assert (out / "last.pt").is_file()
    with pytest.raises(ValueError, match="already holds a run"):
        finetune(INIT, out, _tiny(), progress=False)
    result = finetune(INIT, out, resume=True, progress=False)
    assert result["timesteps"] == 32
    assert [row["timesteps"] for row in result["evaluations"]][0] == 0


def test_a_config_that_cannot_build_leaves_no_run(tmp_path) -> None:
    out = tmp_path / "ft"
    bad = _tiny(env_overrides={**TINY_ENV, "local_map_size": 20})  # BC net wants 40
    with pytest.raises(ValueError, match="map_size"):
        finetune(INIT, out, bad, progress=False)
    assert not (out / "config.json").exists()
    assert finetune(INIT, out, _tiny(), progress=False)["timesteps"] == 32


def test_resume_keeps_tuple_valued_env_overrides(tmp_path) -> None:
    """config.json stores env_overrides as JSON (tuples become lists); a tuple field such
    as obstacle_lengths must still resume."""
    config = _tiny(env_overrides={**TINY_ENV, "obstacle_lengths": (1.0, 2.0)})
    out = tmp_path / "ft"
    finetune(INIT, out, config, progress=False)
    result = finetune(INIT, out, resume=True, timesteps=64, progress=False)
    assert result["timesteps"] == 64


@pytest.mark.parametrize(
    "flags, named",
    [(["--timesteps", "0"], "timesteps"), (["--batch-size", "1"], "batch_size")],
)
def test_cli_finetune_rejects_bad_budgets(flags, named, tmp_path, monkeypatch, capsys) -> None:
    """``--timesteps 0`` is an error (not the default 20000); so is ``--batch-size 1``."""
    calls = []

    def fake_finetune(init, out, config, resume=False, timesteps=None):
        calls.append(config)  # never train here, whatever the CLI passes
        return {"out": str(out), "timesteps": 0, "baseline": None, "best": None, "final": None}

    monkeypatch.setattr(finetune_module, "finetune", fake_finetune)
    code = main(["finetune", "--init", INIT, "--out", str(tmp_path / "ft"), *flags])
    assert (code, calls) == (2, [])
    assert named in capsys.readouterr().err


def test_resuming_a_finished_run_is_a_no_op(warmup_run, tmp_path) -> None:
    """Running the same ``--resume`` again after the run finished changes nothing (a
    loaded PPO model has no logger before it learns)."""
    out = tmp_path / "ft"
    shutil.copytree(warmup_run[0], out)
    before = json.loads((out / "progress.json").read_text())
    result = finetune(INIT, out, resume=True, progress=False)
    assert result["timesteps"] == 32
    assert result["evaluations"] == before["evaluations"]
    assert main(["finetune", "--init", INIT, "--out", str(out), "--resume"]) == 0
