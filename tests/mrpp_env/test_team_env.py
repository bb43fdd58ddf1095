"""MRPPTeamEnv: the single-agent Gymnasium view of the team (mrpp_env.team_env)."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.vec_env import DummyVecEnv

import mrpp_env
from mrpp_env import STOP_ACTION, MRPPTeamEnv
from mrpp_env.team_env import PER_ROBOT_KEYS

TINY = {"n_robots": 4, "n_obstacles": 5, "max_cycles": 25}
# A small, crowded arena: random moves bump into walls, obstacles and teammates.
CROWDED = {"n_robots": 4, "n_obstacles": 5, "max_cycles": 25, "arena_size": 8.0}
# No obstacles, a long horizon: the expert brings every robot home.
EASY = {"n_robots": 3, "n_obstacles": 0, "max_cycles": 100}
ALL_KEYS = (*PER_ROBOT_KEYS, "active")


def _expert(info: dict) -> np.ndarray:
    """The team action of the expert labels (finished robots get STOP)."""
    labels = info["expert_action"]
    return np.where(labels < 0, STOP_ACTION, labels).astype(np.int64)


def _stop(n: int) -> np.ndarray:
    return np.full(n, STOP_ACTION, dtype=np.int64)


def _assert_obs_equal(a: dict, b: dict) -> None:
    assert set(a) == set(b) == set(ALL_KEYS)
    for key in ALL_KEYS:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


# --------------------------------------------------------------------------- 1
@pytest.mark.parametrize("team_reward", ["sum", "mean"])
@pytest.mark.parametrize("seed", [0, 6])
def test_rows_and_reward_match_parallel_env(team_reward: str, seed: int) -> None:
    team = MRPPTeamEnv(team_reward=team_reward, **CROWDED)
    par = mrpp_env.parallel_env(**CROWDED)
    n = team.config.n_robots
    rng = np.random.default_rng(seed)

    obs, info = team.reset(seed=seed)
    pobs, pinfos = par.reset(seed=seed)
    assert team.observation_space.contains(obs)
    np.testing.assert_array_equal(obs["active"], np.ones(n, dtype=np.float32))
    for i, agent in enumerate(par.possible_agents):
        for key in PER_ROBOT_KEYS:
            np.testing.assert_array_equal(obs[key][i], pobs[agent][key], err_msg=key)
        assert info["expert_action"][i] == pinfos[agent]["expert_action"]

    collisions = 0
    steps = 0
    done = False
    while not done:
        action = _expert(info)
        random_rows = rng.random(n) < 0.6
        action[random_rows] = rng.integers(0, 9, size=int(random_rows.sum()))
        # Junk for the robots that already finished: it must be ignored.
        action[obs["active"] == 0] = rng.integers(-5, 100, size=int((obs["active"] == 0).sum()))
        live = list(par.agents)
        pactions = {a: int(action[int(a.split("_")[1])]) for a in live}

        obs, reward, terminated, truncated, info = team.step(action)
        pobs, prewards, pterms, ptruncs, pinfos = par.step(pactions)
        steps += 1
        done = terminated or truncated
        assert done == (not par.agents)
        assert team.observation_space.contains(obs)

        values = list(prewards.values())
        assert len(values) == len(live)
        expected = sum(values) if team_reward == "sum" else sum(values) / len(values)
        assert reward == pytest.approx(expected, rel=1e-12, abs=1e-12)
        assert isinstance(reward, float)

        reached = par.reached
        np.testing.assert_array_equal(obs["active"], (~reached).astype(np.float32))
        for i, agent in enumerate(par.possible_agents):
            if reached[i]:
                for key in PER_ROBOT_KEYS:
                    assert not obs[key][i].any(), (key, agent)
                assert info["expert_action"][i] == -1
            else:
                assert agent in pobs
                for key in PER_ROBOT_KEYS:
                    np.testing.assert_array_equal(
                        obs[key][i], pobs[agent][key], err_msg=f"{key} {agent} step {steps}"
                    )
                assert info["expert_action"][i] == pinfos[agent]["expert_action"]
        step_collisions = sum(bool(i["collided"]) for i in pinfos.values())
        assert info["collisions"] == step_collisions
        assert info["reached"] == int(reached.sum())
        collisions += step_collisions
    assert collisions > 0, "the random actions should have caused some contact"


# --------------------------------------------------------------------------- 2
def test_finished_robots_stay_finished_and_actions_are_ignored() -> None:
    env = MRPPTeamEnv(**TINY)
    n = env.config.n_robots
    obs, info = env.reset(seed=0)
    finished_at: dict[int, int] = {}
    checked_live_error = False
    done = False
    step = 0
    while not done:
        action = _expert(info)
        finished = np.flatnonzero(obs["active"] == 0)
        action[finished] = 99
        live = np.flatnonzero(obs["active"] == 1)
        if len(finished) and not checked_live_error:
            before = env.parallel_env.num_steps
            for bad in (9, -1, 99):
                wrong = action.copy()
                wrong[live[0]] = bad
                with pytest.raises(ValueError, match="out of range"):
                    env.step(wrong)
            assert env.parallel_env.num_steps == before, "a rejected action must not step"
            checked_live_error = True
        # The caller scribbling on a returned observation must not leak into the next one.
        for value in obs.values():
            value.fill(np.nan)
        obs, _, terminated, truncated, info = env.step(action)
        step += 1
        done = terminated or truncated
        for i in np.flatnonzero(obs["active"] == 0):
            finished_at.setdefault(int(i), step)
        for i, first in finished_at.items():
            assert obs["active"][i] == 0, (i, first, step)
            for key in PER_ROBOT_KEYS:
                assert not obs[key][i].any(), (key, i, first, step)
        for key in ALL_KEYS:
            assert not np.isnan(obs[key]).any(), key
        for i in np.flatnonzero(obs["active"] == 1):
            assert np.any(obs["lidar"][i] > 0), i
    assert finished_at, "the expert should bring some robot home in this config"
    assert checked_live_error
    assert len(finished_at) < n or terminated
    with pytest.raises(RuntimeError):
        env.step(_stop(n))


def test_bad_actions_and_step_before_reset() -> None:
    env = MRPPTeamEnv(**TINY)
    n = env.config.n_robots
    with pytest.raises(RuntimeError, match="reset"):
        env.step(_stop(n))
    env.reset(seed=1)
    for bad in (
        np.full(n + 1, STOP_ACTION),
        np.full(n - 1, STOP_ACTION),
        np.full((n, 1), STOP_ACTION),
        np.full((1, n), STOP_ACTION),
        np.int64(STOP_ACTION),
    ):
        with pytest.raises(ValueError, match="shape"):
            env.step(bad)
    for bad in (
        np.full(n, float(STOP_ACTION)),
        np.full(n, float(STOP_ACTION), dtype=np.float32),
        [float(STOP_ACTION)] * n,
        np.ones(n, dtype=bool),
    ):
        with pytest.raises(ValueError, match="dtype"):
            env.step(bad)
    assert env.parallel_env.num_steps == 0
    # Lists of ints and other integer dtypes are fine.
    env.step([STOP_ACTION] * n)
    env.step(np.full(n, STOP_ACTION, dtype=np.uint8))
    assert env.parallel_env.num_steps == 2


# --------------------------------------------------------------------------- 3
def test_terminated_only_when_every_robot_reached() -> None:
    env = MRPPTeamEnv(**EASY)
    n = env.config.n_robots
    obs, info = env.reset(seed=5)
    assert "is_success" not in info and "success_rate" not in info
    terminated = truncated = False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(_expert(info))
        if not (terminated or truncated):
            assert obs["active"].any()
            assert "is_success" not in info and "success_rate" not in info
    assert terminated and not truncated
    assert env.parallel_env.num_steps < env.config.max_cycles
    assert info["is_success"] is True
    assert info["success_rate"] == 1.0
    assert info["reached"] == n
    np.testing.assert_array_equal(obs["active"], np.zeros(n, dtype=np.float32))
    for key in PER_ROBOT_KEYS:
        assert not obs[key].any(), key
    with pytest.raises(RuntimeError):
        env.step(_stop(n))


def test_truncated_when_max_cycles_hit_with_robots_left() -> None:
    cfg = {**TINY, "max_cycles": 4}
    env = MRPPTeamEnv(**cfg)
    n = env.config.n_robots
    obs, info = env.reset(seed=2)
    for step in range(1, 5):
        obs, _, terminated, truncated, info = env.step(_stop(n))
        assert not terminated
        assert truncated == (step == 4)
    assert info["is_success"] is False
    assert info["success_rate"] == 0.0
    assert info["reached"] == 0
    # Truncated robots did not reach: they keep active = 1 and their observation rows.
    np.testing.assert_array_equal(obs["active"], np.ones(n, dtype=np.float32))
    for i in range(n):
        assert obs["lidar"][i].any() and obs["local_map"][i].any(), i
    with pytest.raises(RuntimeError):
        env.step(_stop(n))


def test_truncation_with_some_robots_reached() -> None:
    env = MRPPTeamEnv(**TINY)
    n = env.config.n_robots
    obs, info = env.reset(seed=0)
    terminated = truncated = False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(_expert(info))
    reached = env.parallel_env.reached
    assert truncated and not terminated
    assert 0 < reached.sum() < n, "this seed should leave some, not all, robots out"
    np.testing.assert_array_equal(obs["active"], (~reached).astype(np.float32))
    assert info["is_success"] is False
    assert info["success_rate"] == pytest.approx(reached.sum() / n)
    for i in np.flatnonzero(~reached):
        assert obs["lidar"][i].any(), i


# --------------------------------------------------------------------------- 4
def test_dummy_vec_env_terminal_observation() -> None:
    cfg = {**TINY, "max_cycles": 6}
    seed = 7
    venv = DummyVecEnv([lambda: MRPPTeamEnv(**cfg)])
    ref = MRPPTeamEnv(**cfg)
    n = ref.config.n_robots
    venv.seed(seed)
    vobs = venv.reset()
    robs, _ = ref.reset(seed=seed)
    for key in ALL_KEYS:
        np.testing.assert_array_equal(vobs[key][0], robs[key], err_msg=key)

    for step in range(1, cfg["max_cycles"] + 1):
        vobs, vrew, vdone, vinfos = venv.step(_stop(n)[None])
        robs, rrew, rterm, rtrunc, _ = ref.step(_stop(n))
        assert vrew[0] == pytest.approx(rrew)
        assert bool(vdone[0]) == (rterm or rtrunc) == (step == cfg["max_cycles"])
        if not vdone[0]:
            for key in ALL_KEYS:
                np.testing.assert_array_equal(vobs[key][0], robs[key], err_msg=key)
    assert rtrunc and not rterm
    info = vinfos[0]
    assert info["TimeLimit.truncated"] is True
    assert info["is_success"] is False
    _assert_obs_equal(info["terminal_observation"], robs)
    # The vec env auto-reset without a seed: the wrapped generator continues.
    next_obs, _ = ref.reset()
    _assert_obs_equal({k: v[0] for k, v in vobs.items()}, next_obs)
    assert not np.array_equal(next_obs["goal"], robs["goal"])
    venv.close()


def test_seeding_gives_same_or_different_worlds() -> None:
    a, b = MRPPTeamEnv(**TINY), MRPPTeamEnv(**TINY)
    obs_a, _ = a.reset(seed=42)
    obs_b, _ = b.reset(seed=42)
    _assert_obs_equal(obs_a, obs_b)
    np.testing.assert_array_equal(a.parallel_env.layout.obstacles, b.parallel_env.layout.obstacles)
    # Same seed as the parallel env gives the same world.
    par = mrpp_env.parallel_env(**TINY)
    par.reset(seed=42)
    np.testing.assert_array_equal(par.layout.obstacles, a.parallel_env.layout.obstacles)
    np.testing.assert_array_equal(par.layout.starts, a.parallel_env.layout.starts)
    # options={"layout": ...} replays the world.
    c = MRPPTeamEnv(**TINY)
    _assert_obs_equal(c.reset(options={"layout": a.parallel_env.layout})[0], obs_a)
    # Unseeded resets continue the generator identically.
    _assert_obs_equal(a.reset()[0], b.reset()[0])

    obs_c, _ = b.reset(seed=43)
    assert not np.array_equal(obs_a["goal"], obs_c["goal"])
    assert not np.array_equal(a.parallel_env.layout.starts, b.parallel_env.layout.starts)


# --------------------------------------------------------------------------- 5
def test_gymnasium_checker() -> None:
    gym_check_env(MRPPTeamEnv(**TINY), skip_render_check=True)


def test_sb3_checker() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        sb3_check_env(MRPPTeamEnv(**TINY), warn=True)


def test_gymnasium_make() -> None:
    env = gymnasium.make(mrpp_env.TEAM_ENV_ID, n_robots=3, n_obstacles=4)
    assert mrpp_env.TEAM_ENV_ID == "mrpp/MRPPTeam-v0"
    inner = env.unwrapped
    assert isinstance(inner, MRPPTeamEnv)
    assert inner.config.n_robots == 3 and inner.config.n_obstacles == 4
    assert env.action_space == gymnasium.spaces.MultiDiscrete([9, 9, 9])
    obs, _ = env.reset(seed=0)
    assert obs["local_map"].shape[0] == 3 and obs["neighbor_mask"].shape == (3, 3)
    obs, reward, terminated, truncated, _ = env.step(_stop(3))
    assert env.observation_space.contains(obs)
    assert isinstance(reward, float) and not terminated and not truncated
    env.close()


# --------------------------------------------------------------------------- 6
def test_bad_team_reward() -> None:
    with pytest.raises(ValueError, match="team_reward"):
        MRPPTeamEnv(team_reward="bogus", **TINY)
