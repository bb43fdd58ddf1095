"""``resolve_policy``: one resolution of 'which policy' for every entry point."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")

import mrpp_env  # noqa: E402
from mrpp_agents.policy import (  # noqa: E402
    ExpertPolicy,
    FunctionPolicy,
    Policy,
    TeamFunctionPolicy,
    TorchPolicy,
)
from mrpp_agents.registry import (  # noqa: E402
    NAMED_POLICIES,
    load_object,
    policy_from_object,
    resolve_policy,
    resolve_run_dir,
)
from mrpp_env.episode import expert_policy  # noqa: E402
from mrpp_env.geometry import ACTION_DIRECTIONS  # noqa: E402

SOURCE = """
import numpy as np
from mrpp_agents.policy import Policy
from mrpp_env.geometry import ACTION_DIRECTIONS

class Toward(Policy):
    def scores(self, observations, graph, infos):
        return {a: ACTION_DIRECTIONS @ np.asarray(o["goal"], float) for a, o in observations.items()}

class Configured(Toward):
    def __init__(self, config):
        self.config = config

INSTANCE = Toward()

def factory():
    return Toward()

def team(observations, infos):
    return {a: 8 for a in observations}

def team_factory(config):
    return team

class Holder:
    @staticmethod
    def make():
        return Toward()

NOT_A_POLICY = 3
"""


@pytest.fixture
def user_file(tmp_path):
    path = tmp_path / "user_policies.py"
    path.write_text(SOURCE)
    return path


def test_every_form_resolves(user_file) -> None:
    config = mrpp_env.EnvConfig(n_robots=4)
    expert = ExpertPolicy()
    assert resolve_policy(expert) is expert
    assert isinstance(resolve_policy("expert"), ExpertPolicy)
    assert isinstance(resolve_policy("geognn-pretrained"), TorchPolicy)
    assert isinstance(resolve_policy(resolve_run_dir("cnn-pretrained")), TorchPolicy)
    team = resolve_policy(expert_policy)
    assert isinstance(team, TeamFunctionPolicy) and team.uses_expert_labels
    for attr, kind in (
        ("Toward", "Toward"),
        ("INSTANCE", "Toward"),
        ("factory", "Toward"),
        ("Holder.make", "Toward"),
        ("Configured", "Configured"),
        ("team", "TeamFunctionPolicy"),
        ("team_factory", "TeamFunctionPolicy"),
    ):
        policy = resolve_policy(f"{user_file}:{attr}", config)
        assert type(policy).__name__ == kind, attr
    assert resolve_policy(f"{user_file}:Configured", config).config is config
    assert isinstance(resolve_policy("mrpp_agents.policy:ExpertPolicy"), ExpertPolicy)
    assert set(NAMED_POLICIES) >= {"expert"}


@pytest.mark.parametrize(
    "spec, needle",
    [
        (
            "nope",
            "policy must be expert, greedy, greedy-safe, cnn-pretrained, geognn-pretrained, a run",
        ),
        ("missing.py:x", "policy file 'missing.py' of 'missing.py:x' does not exist"),
        ("no_such_module_xyz:x", "policy module 'no_such_module_xyz' of"),
        ("mrpp_agents.policy:Nope", "has no attribute 'Nope'"),
        (3, "policy must be a Policy, a team function or one of"),
    ],
)
def test_bad_specs_name_the_forms(spec, needle) -> None:
    with pytest.raises(ValueError, match=needle):
        resolve_policy(spec)


def test_non_policy_attribute_and_bad_run_dir(user_file, tmp_path) -> None:
    with pytest.raises(ValueError, match="int is not a Policy"):
        resolve_policy(f"{user_file}:NOT_A_POLICY")
    with pytest.raises(ValueError, match="run must be a run directory or one of"):
        resolve_run_dir(tmp_path / "absent")
    assert load_object(f"{user_file}:NOT_A_POLICY") == 3
    assert load_object(f"{user_file}:INSTANCE") is load_object(f"{user_file}:INSTANCE")


def test_team_function_policy_accepts_actions_or_scores() -> None:
    obs = {"robot_0": {}, "robot_1": {}}
    scores = TeamFunctionPolicy(lambda o, i: {"robot_0": 3, "robot_1": np.arange(9.0)})
    out = scores.scores(obs, None, {})
    assert out["robot_0"].tolist() == np.eye(9)[3].tolist()
    assert out["robot_1"].tolist() == list(range(9))
    with pytest.raises(ValueError, match="outside 0..8"):
        TeamFunctionPolicy(lambda o, i: {a: 9 for a in o}).scores(obs, None, {})
    with pytest.raises(ValueError, match="returned nothing for 'robot_1'"):
        TeamFunctionPolicy(lambda o, i: {"robot_0": 1}).scores(obs, None, {})
    with pytest.raises(ValueError, match="must return a dict"):
        TeamFunctionPolicy(lambda o, i: [1, 2]).scores(obs, None, {})


def test_uses_expert_labels_follows_wrappers() -> None:
    from mrpp_agents.safety import SafeSequentialPolicy

    assert ExpertPolicy().uses_expert_labels
    assert SafeSequentialPolicy(ExpertPolicy()).uses_expert_labels
    toward = FunctionPolicy(lambda obs: ACTION_DIRECTIONS @ obs["goal"])
    assert not toward.uses_expert_labels
    assert not SafeSequentialPolicy(toward).uses_expert_labels
    assert not policy_from_object(lambda o, i: {}).uses_expert_labels


def test_load_policy_checks_the_device_first() -> None:
    import torch

    from mrpp_agents.registry import check_device, load_policy

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    with pytest.raises(ValueError, match=r"device='cuda' but CUDA is not available"):
        load_policy("geognn-pretrained", device="cuda")
    with pytest.raises(ValueError, match="must be a torch device"):
        check_device("gpu0")
    assert isinstance(Policy, type)
