"""``FinetuneConfig``: validation, what PPO cannot build, JSON round trip."""

from __future__ import annotations

import json
from dataclasses import asdict

import pytest
from rl_support import (
    _tiny,
)

from mrpp_agents.rl import (
    FinetuneConfig,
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
