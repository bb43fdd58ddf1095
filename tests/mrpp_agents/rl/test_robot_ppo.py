"""RobotPPO: per-robot rewards, GAE, likelihoods and the end-to-end fine-tuning path."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

import mrpp_env  # noqa: E402
from mrpp_agents.policies.pretrained import pretrained_path  # noqa: E402
from mrpp_agents.policies.protocol import TorchPolicy  # noqa: E402
from mrpp_agents.rl import FinetuneConfig, finetune, load_bc_weights  # noqa: E402
from mrpp_agents.rl.config import BC_KL  # noqa: E402
from mrpp_agents.rl.robot_ppo import (  # noqa: E402
    RobotGNNPolicy,
    RobotPPO,
    RobotRolloutBuffer,
    kl_to,
)
from mrpp_agents.runs.checkpoint import load_network  # noqa: E402
from mrpp_env.team_env import MRPPTeamEnv, team_observation_space  # noqa: E402

TINY = {"n_robots": 4, "n_obstacles": 5, "max_cycles": 6, "expert_labels": False}


def _model(n_steps=8, seed=0, policy_kwargs=None, ppo_kwargs=None, **env) -> RobotPPO:
    net = load_network(pretrained_path("geognn-pretrained"))
    config = mrpp_env.EnvConfig(**{**TINY, **env})
    venv = DummyVecEnv([lambda: MRPPTeamEnv(config)])
    ppo = {"n_steps": n_steps, "batch_size": 4, "n_epochs": 1, "seed": seed, **(ppo_kwargs or {})}
    model = RobotPPO(
        RobotGNNPolicy,
        venv,
        policy_kwargs={"net_config": net.config(), **(policy_kwargs or {})},
        **ppo,
    )
    load_bc_weights(model.policy, net.state_dict())
    return model


class _NoOp(BaseCallback):
    def _on_step(self) -> bool:
        return True


def _collect(model: RobotPPO) -> RobotRolloutBuffer:
    model._setup_learn(model.n_steps, None)
    callback = _NoOp()
    callback.init_callback(model)
    assert model.collect_rollouts(model.env, callback, model.rollout_buffer, model.n_steps)
    return model.rollout_buffer


def test_robot_rewards_in_info_add_up_to_the_team_reward() -> None:
    env = MRPPTeamEnv(**TINY)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(6):
        live_before = obs["active"] > 0
        obs, reward, terminated, truncated, info = env.step(rng.integers(0, 9, 4))
        np.testing.assert_array_equal(info["robot_acted"], live_before)
        assert info["robot_rewards"][~live_before].tolist() == [0.0] * int((~live_before).sum())
        assert info["robot_rewards"].sum() == pytest.approx(reward, abs=1e-12)
        if terminated or truncated:
            break


def test_per_robot_gae_matches_a_hand_computation() -> None:
    space = team_observation_space(mrpp_env.EnvConfig(n_robots=2))
    from gymnasium import spaces

    buffer = RobotRolloutBuffer(
        3,
        space,
        spaces.MultiDiscrete([9, 9]),
        gamma=0.9,
        gae_lambda=0.5,
        n_envs=1,
        n_robots=2,
        n_actions=9,
    )
    buffer.reset()
    obs = {k: np.zeros((1, *s.shape), dtype=np.float32) for k, s in space.spaces.items()}
    # robot 0 reaches at t=1 (its trajectory ends), robot 1 drives on past the buffer
    rewards = [[1.0, 0.5], [10.0, 0.5], [0.0, 0.5]]
    values = [[2.0, 1.0], [5.0, 1.5], [4.0, 2.0]]  # a finished row may hold any value
    live = [[1, 1], [1, 1], [0, 1]]
    ends = [[0, 0], [1, 0], [0, 0]]
    for t in range(3):
        buffer.add_robots(
            obs,
            np.zeros((1, 2), dtype=np.int64),
            np.array([rewards[t]]),
            torch.tensor([values[t]]),
            torch.zeros(1, 2),
            np.array([live[t]], dtype=np.float32),
            np.array([ends[t]], dtype=np.float32),
        )
    buffer.compute_robot_advantages(torch.tensor([[0.0, 3.0]]))
    g, lam = 0.9, 0.5
    # robot 0: delta_1 = 10 - 5 (no bootstrap); delta_0 = 1 + g*5 - 2
    d1 = 10.0 - 5.0
    d0 = 1.0 + g * 5.0 - 2.0
    expected0 = [d0 + g * lam * d1, d1, 0.0]  # t=2: not live, no advantage
    # robot 1: bootstraps through every step and from last_values = 3
    e2 = 0.5 + g * 3.0 - 2.0
    e1 = 0.5 + g * 2.0 - 1.5 + g * lam * e2
    e0 = 0.5 + g * 1.5 - 1.0 + g * lam * e1
    np.testing.assert_allclose(buffer.robot_advantages[:, 0, 0], expected0, rtol=1e-6)
    np.testing.assert_allclose(buffer.robot_advantages[:, 0, 1], [e0, e1, e2], rtol=1e-6)
    np.testing.assert_allclose(
        buffer.robot_returns, buffer.robot_advantages + buffer.robot_values, rtol=1e-6
    )


def test_collected_likelihoods_are_reproduced_and_episodes_end_per_robot() -> None:
    model = _model(n_steps=8)  # max_cycles 6: the team episode ends inside the rollout
    buffer = _collect(model)
    obs = {k: torch.as_tensor(v[:, 0]) for k, v in buffer.observations.items()}
    actions = torch.as_tensor(buffer.actions[:, 0])
    with torch.no_grad():
        values, log_prob, _ = model.policy.robot_evaluate(obs, actions)
    live = buffer.live[:, 0] > 0
    np.testing.assert_allclose(
        log_prob.numpy()[live], buffer.robot_log_probs[:, 0][live], atol=1e-5
    )
    np.testing.assert_allclose(values.numpy(), buffer.robot_values[:, 0], atol=1e-5)
    # every robot live at the episode's last step (t = 5) ends its trajectory there
    np.testing.assert_array_equal(buffer.robot_ends[5, 0], buffer.live[5, 0])
    assert buffer.live[6, 0].all()  # a fresh episode: everyone drives again
    # finished robots' entries carry no advantage
    assert (buffer.robot_advantages[:, 0][~live] == 0).all()


def test_robot_policy_acts_like_the_bc_policy_before_any_update() -> None:
    model = _model(n_robots=8, n_obstacles=5)
    net = load_network(pretrained_path("geognn-pretrained"))
    config = mrpp_env.EnvConfig(**{**TINY, "n_robots": 8})
    penv, tenv = mrpp_env.parallel_env(config), MRPPTeamEnv(config)
    obs, infos = penv.reset(seed=5)
    team, _ = tenv.reset(seed=5)
    reference = TorchPolicy(net)(obs, infos)
    with torch.no_grad():
        actions, _, _ = model.policy.robot_forward(
            model.policy.obs_to_tensor(team)[0], deterministic=True
        )
    assert [int(actions[0, int(a.split("_")[1])]) for a in reference] == list(reference.values())


def test_finetune_with_robot_and_team_advantages(tmp_path) -> None:
    common = dict(
        timesteps=32,
        n_envs=1,
        n_steps=16,
        batch_size=8,
        n_epochs=1,
        critic_warmup=0,
        eval_every=32,
        eval_maps=1,
        env_overrides={"n_robots": 3, "n_obstacles": 4, "max_cycles": 20},
    )
    results = {}
    for advantages in ("robot", "team"):
        config = FinetuneConfig(advantages=advantages, **common)
        results[advantages] = finetune(
            "geognn-pretrained", tmp_path / advantages, config, progress=False
        )
        assert results[advantages]["timesteps"] == 32
    last = torch.load(tmp_path / "robot" / "last.pt", weights_only=True)
    assert last["algorithm"] == "RobotPPO"
    assert any(k.startswith("robot_critic.") for k in last["policy"])
    assert not any(k.startswith(("value_net.", "mlp_extractor.critic.")) for k in last["policy"])
    resumed = finetune("geognn-pretrained", tmp_path / "robot", resume=True, timesteps=48)
    assert resumed["timesteps"] == 48
    with pytest.raises(ValueError, match="advantages"):
        FinetuneConfig(advantages="agent")


def test_temperature_tempers_the_trained_policy_but_not_the_deployed_argmax() -> None:
    cold = _model()
    cold.policy.temperature = 0.25
    warm = _model()
    team, _ = MRPPTeamEnv(mrpp_env.EnvConfig(**TINY)).reset(seed=2)
    obs = warm.policy.obs_to_tensor(team)[0]
    with torch.no_grad():
        warm_logits, _ = warm.policy.robot_heads(obs)
        cold_logits, _ = cold.policy.robot_heads(obs)
        cold_actions, _, cold_logp = cold.policy.robot_forward(obs, deterministic=True)
        warm_actions, _, warm_logp = warm.policy.robot_forward(obs, deterministic=True)
    torch.testing.assert_close(cold_logits, warm_logits / 0.25)
    assert torch.equal(cold_actions, warm_actions)  # argmax: what is deployed
    assert (cold_logp > warm_logp).all()  # the sharper policy is surer of it
    # sampled rollouts follow softmax(logits / τ), and their stored likelihoods are its
    buffer = _collect(cold)
    o = {k: torch.as_tensor(v[:, 0]) for k, v in buffer.observations.items()}
    with torch.no_grad():
        _, logp, _ = cold.policy.robot_evaluate(o, torch.as_tensor(buffer.actions[:, 0]))
    live = buffer.live[:, 0] > 0
    np.testing.assert_allclose(logp.numpy()[live], buffer.robot_log_probs[:, 0][live], atol=1e-5)


def test_temperature_is_a_checked_config_field_that_reaches_the_policy(tmp_path) -> None:
    with pytest.raises(ValueError, match="temperature"):
        FinetuneConfig(temperature=0.0)
    with pytest.raises(ValueError, match="temperature != 1 needs advantages='robot'"):
        FinetuneConfig(temperature=0.5, advantages="team")
    with pytest.raises(ValueError, match="RobotGNNPolicy.temperature"):
        _model(policy_kwargs={"temperature": -1.0})
    # a run records it and its model samples from the tempered policy
    config = FinetuneConfig(
        timesteps=16, n_envs=1, n_steps=8, batch_size=4, n_epochs=1, critic_warmup=0,
        eval_every=16, eval_maps=1, temperature=0.5,
        env_overrides={"n_robots": 3, "n_obstacles": 4, "max_cycles": 20},
    )  # fmt: skip
    finetune("geognn-pretrained", tmp_path / "run", config, progress=False)
    recorded = json.loads((tmp_path / "run" / "config.json").read_text())
    stored = FinetuneConfig.from_json(recorded["training"]["finetune"])
    assert stored.temperature == 0.5
    # config.json of a run made before the field existed: the untempered policy
    old = config.to_json()
    del old["temperature"]
    assert FinetuneConfig.from_json(old).temperature == 1.0


def test_kl_to_is_the_categorical_kl() -> None:
    gen = torch.Generator().manual_seed(0)
    p, q = torch.randn(3, 4, 9, generator=gen), torch.randn(3, 4, 9, generator=gen)
    expected = torch.distributions.kl_divergence(
        torch.distributions.Categorical(logits=p), torch.distributions.Categorical(logits=q)
    )
    torch.testing.assert_close(kl_to(p, q), expected)
    torch.testing.assert_close(kl_to(p, p + 3.0), torch.zeros(3, 4))  # shift-invariant


def _drift_from_bc(bc_kl: float) -> tuple[float, RobotPPO]:
    """Mean KL(BC || policy) over a rollout's live robots after one big-step update."""
    ppo = {"learning_rate": 3e-3, "n_epochs": 4, "bc_kl": bc_kl, "target_kl": None}
    model = _model(n_steps=16, ppo_kwargs=ppo)
    model.anchor_to(load_network(pretrained_path("geognn-pretrained")).state_dict())
    buffer = _collect(model)
    model.train()
    obs = {
        k: torch.as_tensor(buffer.to_torch(v.reshape(-1, *v.shape[2:])))
        for k, v in buffer.observations.items()
    }
    with torch.no_grad():
        kl = kl_to(model.anchor.robot_heads(obs)[0], model.policy.robot_heads(obs)[0])
    live = torch.as_tensor(buffer.live.reshape(-1, buffer.n_robots)) > 0
    return float(kl[live].mean()), model


def test_bc_kl_keeps_the_actor_near_its_anchor() -> None:
    free, _ = _drift_from_bc(0.0)
    anchored, model = _drift_from_bc(10.0)
    assert free > 1e-3  # the big steps do move the unanchored actor
    assert anchored < 0.5 * free
    assert model.logger.name_to_value["train/bc_kl"] > 0
    # the anchor is frozen and is the BC policy, whatever the actor does
    assert not any(p.requires_grad for p in model.anchor.parameters())
    bc = load_network(pretrained_path("geognn-pretrained")).state_dict()
    anchor = model.anchor.mlp_extractor.mapper.state_dict()
    for key, value in anchor.items():
        torch.testing.assert_close(value, bc[f"mapper.{key}"])
    with pytest.raises(RuntimeError, match="needs an anchor"):
        unset = _model(ppo_kwargs={"bc_kl": 1.0})
        _collect(unset)
        unset.train()


def test_bc_kl_is_a_checked_config_field_and_survives_a_resume(tmp_path) -> None:
    with pytest.raises(ValueError, match="bc_kl"):
        FinetuneConfig(bc_kl=-0.1)
    with pytest.raises(ValueError, match="bc_kl != 0 needs advantages='robot'"):
        FinetuneConfig(bc_kl=0.5, advantages="team")
    config = FinetuneConfig(
        timesteps=16, n_envs=1, n_steps=8, batch_size=4, n_epochs=1, critic_warmup=0,
        eval_every=16, eval_maps=1, bc_kl=0.5,
        env_overrides={"n_robots": 3, "n_obstacles": 4, "max_cycles": 20},
    )  # fmt: skip
    finetune("geognn-pretrained", tmp_path / "run", config, progress=False)
    finetune("geognn-pretrained", tmp_path / "run", resume=True, timesteps=24, progress=False)
    recorded = json.loads((tmp_path / "run" / "config.json").read_text())
    assert FinetuneConfig.from_json(recorded["training"]["finetune"]).bc_kl == 0.5
    old = config.to_json()
    del old["bc_kl"]
    assert FinetuneConfig.from_json(old).bc_kl == 0.0  # runs made before the field


def test_bc_kl_defaults_to_the_anchor_with_per_robot_credit_only() -> None:
    assert FinetuneConfig().bc_kl == BC_KL > 0
    assert FinetuneConfig(advantages="team").bc_kl == 0.0  # team PPO has no anchor
    assert FinetuneConfig(bc_kl=0).bc_kl == 0  # off on request
    stored = FinetuneConfig().to_json()
    assert stored["bc_kl"] == BC_KL  # config.json stores the resolved weight
    assert FinetuneConfig.from_json(stored) == FinetuneConfig()
