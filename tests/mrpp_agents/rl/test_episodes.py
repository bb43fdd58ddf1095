"""episodes.csv: every training episode, and why episode j of env k can be paired across runs."""

from __future__ import annotations

import csv

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

from mrpp_agents.rl import FinetuneConfig, finetune  # noqa: E402
from mrpp_agents.rl.episodes import EPISODE_COLUMNS, EPISODES_FILE  # noqa: E402
from mrpp_env.team_env import MRPPTeamEnv  # noqa: E402

TINY = {"n_robots": 3, "n_obstacles": 4, "max_cycles": 10, "expert_labels": False}


def _worlds(actions_of, steps: int = 45) -> list[list[bytes]]:
    """The obstacle layouts each team env starts, in order, under a policy."""
    venv = DummyVecEnv([lambda: MRPPTeamEnv(**TINY)] * 2)
    venv.seed(7)
    venv.reset()
    seen = [[], []]

    def record() -> None:
        for k, env in enumerate(venv.envs):
            layout = env.unwrapped.parallel_env.layout
            key = np.asarray(layout.obstacles, dtype=np.float64).tobytes()
            if not seen[k] or seen[k][-1] != key:
                seen[k].append(key)

    record()
    for t in range(steps):
        venv.step(actions_of(t))
        record()
    return seen


def test_training_worlds_do_not_depend_on_the_policy() -> None:
    rng = np.random.default_rng(0)
    stopping = _worlds(lambda t: np.full((2, 3), 8))
    wandering = _worlds(lambda t: rng.integers(0, 9, (2, 3)))
    for k in range(2):
        n = min(len(stopping[k]), len(wandering[k]))
        assert n >= 3
        assert stopping[k][:n] == wandering[k][:n]
    assert stopping[0][0] != stopping[1][0]  # the envs draw different worlds


def test_finetune_writes_one_row_per_finished_episode(tmp_path) -> None:
    config = FinetuneConfig(
        timesteps=48,
        n_envs=2,
        n_steps=12,
        batch_size=8,
        n_epochs=1,
        critic_warmup=0,
        eval_every=48,
        eval_maps=1,
        env_overrides=TINY,
    )
    finetune("geognn-pretrained", tmp_path / "run", config, progress=False)
    with (tmp_path / "run" / EPISODES_FILE).open() as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == EPISODE_COLUMNS
    assert len(rows) >= 4  # 24 steps per env, episodes of at most 10 steps
    for k in ("0", "1"):
        ordinals = [int(r["episode"]) for r in rows if r["env"] == k]
        assert ordinals == list(range(len(ordinals)))
    for r in rows:
        assert 1 <= int(r["length"]) <= 10
        assert int(r["all_home"]) == (float(r["success_rate"]) == 1.0)


def test_subprocess_envs_give_the_same_run(tmp_path) -> None:
    """vec_env="subproc" steps the same worlds with the same actions as "dummy"."""
    import torch

    common = dict(
        timesteps=24,
        n_envs=2,
        n_steps=6,
        batch_size=4,
        n_epochs=1,
        critic_warmup=0,
        eval_every=24,
        eval_maps=1,
        env_overrides=TINY,
    )
    for vec_env in ("dummy", "subproc"):
        config = FinetuneConfig(vec_env=vec_env, **common)
        finetune("geognn-pretrained", tmp_path / vec_env, config, progress=False)
    episodes = []
    for v in ("dummy", "subproc"):
        with (tmp_path / v / EPISODES_FILE).open() as f:
            episodes.append(list(csv.DictReader(f)))
    assert len(episodes[0]) == len(episodes[1]) >= 2
    for a, b in zip(*episodes):
        # SB3's DummyVecEnv keeps rewards in float32, SubprocVecEnv in float64: the
        # monitor's summed return may differ in the 7th digit; RobotPPO itself reads the
        # float64 per-robot rewards from the infos
        assert float(a.pop("return")) == pytest.approx(float(b.pop("return")), rel=1e-6)
        assert a == b
    models = [
        torch.load(tmp_path / v / "last.pt", weights_only=True)["model"]
        for v in ("dummy", "subproc")
    ]
    for key in models[0]:
        torch.testing.assert_close(models[0][key], models[1][key], rtol=0, atol=0)
    with pytest.raises(ValueError, match="vec_env"):
        FinetuneConfig(vec_env="threads")
