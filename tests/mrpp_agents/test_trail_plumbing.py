"""The channels beyond the paper (the own trail, the obstacle memory) from data set to
closed loop: ``mrpp generate --env trail_length=T --env memory_scale=S`` → ``mrpp
train`` builds a network of that many channels and records the fields → the evaluation
observes the channels; mismatched networks and data are refused naming the fields and
values."""

from __future__ import annotations

import json

import pytest

torch = pytest.importorskip("torch")

import mrpp_env  # noqa: E402
from mrpp_agents.bc.config import ModelSpec, TrainConfig  # noqa: E402
from mrpp_agents.bc.train import train  # noqa: E402
from mrpp_agents.evaluation.closed_loop import evaluate  # noqa: E402
from mrpp_agents.evaluation.worlds import policy_env_config  # noqa: E402
from mrpp_agents.nn import PolicyNet  # noqa: E402
from mrpp_agents.policies.protocol import TorchPolicy  # noqa: E402
from mrpp_agents.policies.registry import load_policy  # noqa: E402
from mrpp_agents.policies.safety import SafeSequentialPolicy  # noqa: E402
from mrpp_env.cli import main as env_main  # noqa: E402

TRAIL = mrpp_env.EnvConfig(trail_length=6)


def test_model_spec_takes_the_channels_from_the_data_set() -> None:
    assert ModelSpec("cnn").build(mrpp_env.EnvConfig()).in_channels == 3
    assert ModelSpec("cnn").build(TRAIL).in_channels == 4
    assert ModelSpec("cnn").build(TRAIL.replace(memory_scale=2)).in_channels == 5
    with pytest.raises(ValueError, match=r"5 channels .*trail_length=6, memory_scale=2"):
        ModelSpec("cnn", options={"in_channels": 4}).build(TRAIL.replace(memory_scale=2))
    with pytest.raises(ValueError, match=r"in_channels=3, but .* 4 channels .*trail_length=6"):
        ModelSpec("cnn", options={"in_channels": 3}).build(TRAIL)


def test_evaluation_env_follows_the_policy() -> None:
    net = PolicyNet("cnn", in_channels=4)
    trained = TorchPolicy(net, env_overrides={"trail_length": 6})
    assert policy_env_config(trained, mrpp_env.EnvConfig()).trail_length == 6
    wrapped = SafeSequentialPolicy(trained, mrpp_env.EnvConfig())
    assert policy_env_config(wrapped, mrpp_env.EnvConfig(n_robots=4)).trail_length == 6
    with pytest.raises(ValueError, match=r"EnvConfig.trail_length=2, but the policy was trained"):
        policy_env_config(trained, mrpp_env.EnvConfig(trail_length=2))
    with pytest.raises(ValueError, match=r"reads 4 local-map channels, the env gives 3"):
        policy_env_config(TorchPolicy(net), mrpp_env.EnvConfig())
    plain = TorchPolicy(PolicyNet("cnn"))
    assert policy_env_config(plain, mrpp_env.EnvConfig()) == mrpp_env.EnvConfig()


@pytest.mark.parametrize(
    "extras", [{"trail_length": 6}, {"trail_length": 6, "memory_scale": 2}], ids=["trail", "both"]
)
def test_generate_train_evaluate_with_the_extra_channels(tmp_path, capsys, extras) -> None:
    channels = 3 + len(extras)
    data = tmp_path / "data"
    code = env_main(
        [
            "generate",
            "--dataset", "simple-random",
            "--snapshots", "20",
            "--source", "rollout",
            "--out", str(data),
            *[arg for key, value in extras.items() for arg in ("--env", f"{key}={value}")],
            "--env", "n_robots=3",
            "--env", "n_obstacles=6",
            "--env", "local_map_size=16",
        ]
    )  # fmt: skip
    assert code == 0
    capsys.readouterr()
    manifest = json.loads((data / "manifest.json").read_text())
    assert {key: manifest["config"][key] for key in extras} == extras
    run = tmp_path / "run"
    config = TrainConfig(epochs=1, iterations=2, batch_size=4, seed=0)
    train("cnn", data, run, config=config, model_options={"features": 16}, progress=False)
    stored = json.loads((run / "config.json").read_text())
    assert stored["model"]["in_channels"] == channels
    assert {key: stored["data"][key] for key in extras} == extras
    policy = load_policy(run)
    assert policy.net.in_channels == channels and policy.env_overrides == extras
    base = mrpp_env.EnvConfig(n_robots=3, n_obstacles=6, local_map_size=16, max_cycles=5)
    result = evaluate(str(run), "simple", maps=1, base_config=base, progress=False)
    assert result.records[0].steps >= 1 and "revisit_rate" in result.summary
