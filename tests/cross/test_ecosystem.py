"""The env in the clients users plug it into, each running whole episodes.

Every library is a ``test`` extra (``pip install -e ".[test]"``); a test whose library is
missing is skipped with the reason. Configs are tiny (3 robots, 5 obstacles, 8×8 maps,
16 rays) so that the file stays well under a minute. RLlib is not covered: its
``ray[rllib]`` extra pins ``gymnasium==1.2.2`` and does not install beside ours.
"""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest

import mrpp_env

TINY = {"n_robots": 3, "n_obstacles": 5, "local_map_size": 8, "lidar_rays": 16}


def _parallel(**extra):
    return mrpp_env.parallel_env(**{**TINY, **extra})


# ------------------------------------------------------------------ torchrl
def _torchrl_expert(td):
    """Follow the expert label that torchrl copies from ``infos`` into the tensordict."""
    td.set(("robot", "action"), td.get(("robot", "info", "expert_action")).long())
    return td


def test_torchrl_masked_mode_runs_whole_episodes() -> None:
    """``use_mask=True, done_on_any=False``: robots finish at different steps and torchrl
    keeps sending their (ignored) actions until the whole team is done."""
    torchrl_pettingzoo = pytest.importorskip("torchrl.envs.libs.pettingzoo")
    base = _parallel(max_cycles=60)
    env = torchrl_pettingzoo.PettingZooWrapper(env=base, use_mask=True, done_on_any=False, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # torchrl's version note; ours, once
        td = env.rollout(max_steps=200, policy=_torchrl_expert, break_when_any_done=True)
    assert bool(td["next", "done"][-1])  # the episode ran to its end
    assert len(td) == base.num_steps
    mask = td["next", "robot", "mask"]  # (T, 3): live after each step
    finished_at = (~mask).float().argmax(dim=0)
    assert mask.shape == (len(td), 3)
    assert len(set(finished_at.tolist())) > 1, "robots should finish at different steps"
    assert td["next", "robot", "done"][-1].all()
    random = env.rollout(max_steps=200, break_when_any_done=True)  # random actions too
    assert bool(random["next", "done"][-1])


def test_torchrl_unmasked_mode_runs_until_the_first_robot_is_done() -> None:
    torchrl_pettingzoo = pytest.importorskip("torchrl.envs.libs.pettingzoo")
    base = _parallel(max_cycles=60)
    env = torchrl_pettingzoo.PettingZooWrapper(env=base, use_mask=False, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        td = env.rollout(max_steps=200, policy=_torchrl_expert, break_when_any_done=True)
    assert bool(td["next", "done"][-1]) and len(td) == base.num_steps
    assert td["next", "robot", "done"][-1].any()
    assert td["next", "robot", "observation", "local_map"].shape == (len(td), 3, 3, 8, 8)


# ------------------------------------------------------------------ tianshou
def test_tianshou_collector_runs_whole_episodes() -> None:
    pytest.importorskip("tianshou")
    from tianshou.algorithm.multiagent.marl import MultiAgentPolicy
    from tianshou.algorithm.random import MARLRandomDiscreteMaskedOffPolicyAlgorithm
    from tianshou.data import Collector
    from tianshou.env import DummyVectorEnv, PettingZooEnv

    def make():
        return PettingZooEnv(mrpp_env.env(**TINY, max_cycles=15))

    probe = make()
    random = MARLRandomDiscreteMaskedOffPolicyAlgorithm.Policy(probe.action_space)
    policy = MultiAgentPolicy(dict.fromkeys(probe.agents, random))
    collector = Collector(policy, DummyVectorEnv([make, make]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        stats = collector.collect(n_episode=4, reset_before_collect=True)
    assert stats.n_collected_episodes == 4
    assert all(0 < n <= 15 * 3 for n in stats.lens)  # one AEC step per robot per cycle


# ------------------------------------------------------------------ SuperSuit -> SB3
def test_supersuit_vec_env_chain_trains_sb3() -> None:
    ss = pytest.importorskip("supersuit")
    sb3 = pytest.importorskip("stable_baselines3")
    par = _parallel(max_cycles=20)
    space = par.observation_space("robot_0")
    # black death (robots finish at different times) needs Box observations
    par = ss.observation_lambda_v0(
        par,
        lambda obs, _: gymnasium.spaces.flatten(space, obs),
        lambda _: gymnasium.spaces.flatten_space(space),
    )
    par = ss.black_death_v3(par)
    vec = ss.pettingzoo_env_to_vec_env_v1(par)
    vec = ss.concat_vec_envs_v1(vec, 2, num_cpus=0, base_class="stable_baselines3")
    assert vec.num_envs == 6  # 2 copies × 3 robots
    # no seed=: SB3 would call VecEnv.seed(), which SuperSuit's ConcatVecEnv lacks
    model = sb3.PPO("MlpPolicy", vec, n_steps=32, batch_size=64, n_epochs=1, device="cpu")
    model.learn(total_timesteps=192)  # > 1 episode of 20 steps per copy
    assert model.num_timesteps >= 192


@pytest.mark.parametrize("wrapper", ["pettingzoo", "supersuit"])
def test_frame_skip_wrappers_draw_from_np_random(wrapper) -> None:
    if wrapper == "supersuit":
        wrap = pytest.importorskip("supersuit").frame_skip_v0
    else:
        from pettingzoo.utils.wrappers.frame_skip import FrameSkipParallelV1 as wrap
    env = wrap(_parallel(max_cycles=20, expert_labels=False), (1, 3))
    env.reset(seed=0)
    steps = 0
    while env.agents:
        env.step({a: 8 for a in env.agents})
        steps += 1
    assert env.unwrapped.num_steps == 20 and steps < 20  # random skips of 1..3 steps
    env.reset(seed=0)  # same seed: same skips
    again = 0
    while env.agents:
        env.step({a: 8 for a in env.agents})
        again += 1
    assert again == steps


# ------------------------------------------------------------------ Gymnasium make_vec
@pytest.mark.parametrize("mode", ["sync", "async"])
def test_gymnasium_make_vec_of_the_team_env(mode) -> None:
    envs = gymnasium.make_vec(
        mrpp_env.TEAM_ENV_ID, num_envs=2, vectorization_mode=mode, max_cycles=10, **TINY
    )
    try:
        obs, _ = envs.reset(seed=0)
        assert obs["lidar"].shape == (2, 3, 16)
        envs.action_space.seed(0)
        episodes = np.zeros(2, dtype=int)
        for _ in range(40):
            obs, reward, terminated, truncated, _ = envs.step(envs.action_space.sample())
            assert reward.shape == (2,)
            episodes += terminated | truncated
            if (episodes >= 2).all():
                break
        assert (episodes >= 2).all()  # two whole episodes per copy, autoreset between
    finally:
        envs.close()
