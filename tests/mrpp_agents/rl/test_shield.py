"""Shielded rollouts: PPO samples exactly what the safe execution runs, with exact likelihoods."""

from __future__ import annotations

import numpy as np
import pytest
import torch

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

import mrpp_env  # noqa: E402
from mrpp_agents.policies.protocol import TorchPolicy  # noqa: E402
from mrpp_agents.policies.safety import SafeSequentialPolicy  # noqa: E402
from mrpp_agents.rl import FinetuneConfig, finetune, load_bc_weights  # noqa: E402
from mrpp_agents.rl.robot_ppo import RobotGNNPolicy, RobotPPO  # noqa: E402
from mrpp_agents.rl.shield import TeamShield  # noqa: E402
from mrpp_env.team_env import MRPPTeamEnv  # noqa: E402

# crowded: 8 robots among many obstacles, so every rule has work to do
CROWDED = {"n_robots": 8, "n_obstacles": 25, "max_cycles": 12, "expert_labels": False}


def _model(net, config: mrpp_env.EnvConfig, n_steps: int = 8) -> RobotPPO:
    venv = DummyVecEnv([lambda: MRPPTeamEnv(config)])
    model = RobotPPO(
        RobotGNNPolicy,
        venv,
        n_steps=n_steps,
        batch_size=4,
        n_epochs=1,
        seed=0,
        policy_kwargs={"net_config": net.config()},
        shield=TeamShield(config, 1),
    )
    load_bc_weights(model.policy, net.state_dict())
    return model


def _batch(team: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {k: v[None] for k, v in team.items()}


def test_noise_free_shield_runs_what_evaluation_deploys(bc_net) -> None:
    """Zero noise: the shield's actions are SafeSequentialPolicy(TorchPolicy)'s, step by
    step, odometry included, on the same world."""
    config = mrpp_env.EnvConfig(**CROWDED)
    model = _model(bc_net, config)
    deployed = SafeSequentialPolicy(TorchPolicy(bc_net), config)
    shield = TeamShield(config, 1)
    penv, tenv = mrpp_env.parallel_env(config), MRPPTeamEnv(config)
    obs, infos = penv.reset(seed=4)
    team, team_info = tenv.reset(seed=4)
    compared = 0
    for _ in range(12):
        if not penv.agents:
            break
        reference = deployed(obs, infos)
        with torch.no_grad():
            logits, _ = model.policy.robot_heads(model.policy.obs_to_tensor(team)[0])
        actions, allowed = shield.sample(_batch(team), logits.numpy(), np.zeros(logits.shape))
        for agent, action in reference.items():
            i = int(agent.split("_")[1])
            assert actions[0, i] == action, (agent, compared)
            assert allowed[0, i, action]
            compared += 1
        obs, _, _, _, infos = penv.step(reference)
        team, _, terminated, truncated, team_info = tenv.step(actions[0])
        shield.observe([team_info], np.array([terminated or truncated]))
    assert compared > 40
    fired = shield.pop_stats()
    assert fired["decisions"] == compared
    assert deployed.stats["static"] + deployed.stats["dynamic"] + deployed.stats["loops"] > 0


def test_gumbel_choice_samples_the_categorical_restricted_to_the_allowed_actions() -> None:
    config = mrpp_env.EnvConfig(n_robots=3, n_obstacles=40, expert_labels=False)
    env = MRPPTeamEnv(config)
    # a start where some robot has blocked moves
    for seed in range(40):
        team, _ = env.reset(seed=seed)
        _, allowed = TeamShield(config, 1).sample(
            _batch(team), np.zeros((1, 3, 9)), np.zeros((1, 3, 9))
        )
        blocked = np.flatnonzero(~allowed[0].all(axis=1))
        if len(blocked):
            break
    else:
        pytest.fail("no start with a blocked move in 40 worlds")
    robot = int(blocked[0])
    mask = allowed[0, robot]
    logits = np.random.default_rng(0).normal(size=(1, 3, 9))
    rng = np.random.default_rng(1)
    draws = 3000
    counts = np.zeros(9)
    for _ in range(draws):
        noise = rng.gumbel(size=(1, 3, 9))
        actions, again = TeamShield(config, 1).sample(_batch(team), logits, noise)
        np.testing.assert_array_equal(again[0, robot], mask)  # no teammate moved first
        counts[actions[0, robot]] += 1
    expected = np.where(mask, np.exp(logits[0, robot]), 0.0)
    expected /= expected.sum()
    assert counts[~mask].sum() == 0
    sigma = np.sqrt(expected * (1 - expected) / draws)
    np.testing.assert_array_less(np.abs(counts / draws - expected), 4 * sigma + 1e-9)


def test_shielded_rollout_stores_masks_and_reproduces_its_likelihoods(bc_net) -> None:
    config = mrpp_env.EnvConfig(**CROWDED)
    model = _model(bc_net, config, n_steps=16)  # max_cycles 12: an episode ends inside
    model._setup_learn(model.n_steps, None)

    class NoOp(BaseCallback):
        def _on_step(self) -> bool:
            return True

    callback = NoOp()
    callback.init_callback(model)
    assert model.collect_rollouts(model.env, callback, model.rollout_buffer, model.n_steps)
    buffer = model.rollout_buffer
    live = buffer.live[:, 0] > 0
    allowed = buffer.allowed[:, 0]
    actions = buffer.actions[:, 0].astype(np.int64)
    executed_ok = np.take_along_axis(allowed, actions[..., None], axis=-1)[..., 0]
    assert executed_ok.all()
    assert (~allowed[live]).any()  # the shield restricted some live robot
    obs = {k: torch.as_tensor(v[:, 0]) for k, v in buffer.observations.items()}
    with torch.no_grad():
        _, masked, _ = model.policy.robot_evaluate(
            obs, torch.as_tensor(actions), torch.as_tensor(allowed)
        )
        _, raw, _ = model.policy.robot_evaluate(obs, torch.as_tensor(actions))
    np.testing.assert_allclose(masked.numpy()[live], buffer.robot_log_probs[:, 0][live], atol=1e-5)
    # the mask matters: without it the executed actions are less likely
    assert (raw.numpy()[live] <= masked.numpy()[live] + 1e-6).all()
    assert (raw.numpy()[live] < masked.numpy()[live] - 1e-3).any()


def test_finetune_with_shielded_rollouts(tmp_path) -> None:
    config = FinetuneConfig(
        timesteps=32,
        n_envs=1,
        n_steps=16,
        batch_size=8,
        n_epochs=1,
        critic_warmup=0,
        eval_every=32,
        eval_maps=1,
        shield_rollouts=True,
        env_overrides={"n_robots": 3, "n_obstacles": 4, "max_cycles": 20},
    )
    result = finetune("geognn-pretrained", tmp_path / "run", config, progress=False)
    assert result["timesteps"] == 32
    with pytest.raises(ValueError, match="shield_rollouts.*advantages"):
        FinetuneConfig(shield_rollouts=True, advantages="team")
    with pytest.raises(ValueError, match="shield_rollouts must be a bool"):
        FinetuneConfig(shield_rollouts=1)


def test_shielded_rollouts_are_the_default_with_per_robot_credit() -> None:
    assert FinetuneConfig().shield_rollouts is True
    assert FinetuneConfig(advantages="team").shield_rollouts is False
    # config.json of a run made before the option existed: it trained on raw rollouts
    stored = FinetuneConfig().to_json()
    del stored["shield_rollouts"]
    assert FinetuneConfig.from_json(stored).shield_rollouts is False
    assert FinetuneConfig.from_json(FinetuneConfig().to_json()).shield_rollouts is True
