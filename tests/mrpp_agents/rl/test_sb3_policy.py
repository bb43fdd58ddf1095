"""The SB3 policy of fine-tuning (``TeamGNNPolicy``): BC-identical start, team graph,
finished robots, critic isolation, weight loading."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from rl_support import (
    TRACE_ENV,
    _finished_step,
    _make_policy,
    _ppo,
    _robot,
)

import mrpp_env
from mrpp_agents.policies.pretrained import pretrained_path
from mrpp_agents.policies.protocol import TorchPolicy
from mrpp_agents.rl import (
    TeamGNNPolicy,
    export_policy_net,
    load_bc_weights,
    team_graph,
)
from mrpp_agents.runs.checkpoint import load_network
from mrpp_env import STOP_ACTION, MRPPTeamEnv
from mrpp_env.graph import graph_from_observations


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
