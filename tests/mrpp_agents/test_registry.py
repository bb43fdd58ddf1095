"""``resolve_policy``: one resolution of 'which policy' for every entry point."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")

import mrpp_env  # noqa: E402
from mrpp_agents.policies.protocol import (  # noqa: E402
    ExpertPolicy,
    FunctionPolicy,
    NoCommunication,
    Policy,
    TeamFunctionPolicy,
    TorchPolicy,
)
from mrpp_agents.policies.registry import (  # noqa: E402
    NAMED_POLICIES,
    load_object,
    policy_from_object,
    resolve_policy,
    resolve_run_dir,
)
from mrpp_agents.policies.safety import SafeSequentialPolicy  # noqa: E402
from mrpp_env.episode import expert_policy  # noqa: E402
from mrpp_env.geometry import ACTION_DIRECTIONS  # noqa: E402

SOURCE = """
import numpy as np
from mrpp_agents.policies.protocol import Policy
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
    assert isinstance(resolve_policy("mrpp_agents.policies.protocol:ExpertPolicy"), ExpertPolicy)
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
        ("mrpp_agents.policies.protocol:Nope", "has no attribute 'Nope'"),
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
    with pytest.raises(ValueError, match=r"returned action 9 for agent 'robot_0', not .* 0\.\.8"):
        TeamFunctionPolicy(lambda o, i: {a: 9 for a in o}).scores(obs, None, {})
    with pytest.raises(ValueError, match=r"returned nothing for live agent\(s\) \['robot_1'\]"):
        TeamFunctionPolicy(lambda o, i: {"robot_0": 1}).scores(obs, None, {})
    with pytest.raises(ValueError, match=r"returned a list \(\[1, 2\]\), not a dict"):
        TeamFunctionPolicy(lambda o, i: [1, 2]).scores(obs, None, {})
    with pytest.raises(ValueError, match=r"unknown agent\(s\) \['robot_2'\]"):  # no N known
        TeamFunctionPolicy(lambda o, i: {"robot_0": 1, "robot_1": 1, "robot_2": 1}).scores(
            obs, None, {}
        )


# --------------------------------------------------- returns checked against the live agents


@pytest.fixture(scope="module")
def live():
    """Real observations and infos of three live robots (``neighbor_mask``: N = 3)."""
    return mrpp_env.parallel_env(n_robots=3, n_obstacles=0).reset(seed=0)


def _every(observations, value):
    return dict.fromkeys(observations, value)


LIVE = r"the live agents are \['robot_0', 'robot_1', 'robot_2'\]"

BAD_TEAM_RETURNS = [
    (
        "extra",
        lambda o: {**_every(o, 8), "robot_99": 3},
        r"^team function 'extra' returned an action \(an int 0\.\.8\) or \(9,\) scores for "
        rf"unknown agent\(s\) \['robot_99'\] \(the first: 3\); {LIVE}$",
    ),
    ("missing", lambda o: {"robot_0": 8}, r"returned nothing for live agent\(s\) \['robot_1', "),
    ("none", lambda o: None, r"^team function 'none' returned None, not a dict agent -> an action"),
    (
        "nine",
        lambda o: _every(o, 9),
        r"returned action 9 for agent 'robot_0', not an int in 0\.\.8",
    ),
    ("floaty", lambda o: _every(o, 3.0), r"'floaty' returned action 3\.0 for agent 'robot_0', not"),
    ("boolean", lambda o: _every(o, True), r"returned action True for agent 'robot_0', not an int"),
    ("word", lambda o: _every(o, "up"), r"returned action 'up' for agent 'robot_0', not an int"),
    ("short", lambda o: _every(o, np.zeros(8)), r"'short' returned scores of shape \(8,\) for "),
    (
        "nan",
        lambda o: _every(o, np.full(9, np.nan)),
        r"returned scores with NaN for agent 'robot_0'",
    ),
    (
        "inf",
        lambda o: _every(o, np.r_[np.inf, np.zeros(8)]),
        r"scores with \+inf for agent 'robot_0'",
    ),
    ("ruled_out", lambda o: _every(o, np.full(9, -np.inf)), r"scores that are all -inf for agent"),
]


@pytest.mark.parametrize(("name", "body", "message"), BAD_TEAM_RETURNS, ids=lambda v: str(v)[:9])
def test_team_function_returns_are_checked_against_the_live_agents(live, name, body, message):
    observations, infos = live

    def fn(observations, infos):
        return body(observations)

    fn.__name__ = name
    policy = TeamFunctionPolicy(fn)
    for run in (policy, SafeSequentialPolicy(policy), NoCommunication(policy)):
        with pytest.raises(ValueError, match=message) as caught:
            run(observations, infos)
        assert type(caught.value).__name__ == "PolicyOutputError"


class _Returns(Policy):
    """A policy whose ``scores`` return ``body(observations)``."""

    def __init__(self, body) -> None:
        self.body = body

    def scores(self, observations, graph, infos):
        return self.body(observations)


BAD_SCORES = [
    (lambda o: None, r"^_Returns\.scores\(\) returned None, not a dict agent -> \(9,\) scores$"),
    (
        lambda o: {**_every(o, np.zeros(9)), "robot_99": np.ones(9)},
        rf"^_Returns\.scores\(\) returned \(9,\) scores for unknown agent\(s\) \['robot_99'\] .*{LIVE}",
    ),
    (lambda o: {"robot_2": np.zeros(9)}, r"returned nothing for live agent\(s\) \['robot_0', "),
    (lambda o: _every(o, np.zeros((3, 3))), r"scores\(\) returned scores of shape \(3, 3\) for"),
    (
        lambda o: _every(o, None),
        r"scores\(\) returned scores of shape \(\) for agent 'robot_0' \(None\), not shape",
    ),
    (
        lambda o: _every(o, {"up": 1}),
        r"scores\(\) returned a dict \(\{'up': 1\}\) for agent 'robot_0', not \(9,\) scores",
    ),
    (lambda o: _every(o, ["a"] * 9), r"scores\(\) returned a list \(\['a', 'a', .*\) for agent"),
    (lambda o: _every(o, np.r_[np.zeros(8), np.inf]), r"scores\(\) returned scores with \+inf"),
]


@pytest.mark.parametrize(("body", "message"), BAD_SCORES, ids=range(len(BAD_SCORES)))
def test_policy_scores_are_checked_naming_the_policy_and_method(live, body, message):
    observations, infos = live
    policy = _Returns(body)
    for run in (policy, SafeSequentialPolicy(policy), NoCommunication(policy)):
        with pytest.raises(ValueError, match=message):
            run(observations, infos)


def test_entries_for_finished_robots_are_ignored_as_the_env_ignores_them(live):
    observations, infos = live
    still = {a: observations[a] for a in ("robot_0", "robot_2")}  # robot_1 has finished
    team = TeamFunctionPolicy(lambda o, i: {"robot_0": 3, "robot_1": "anything", "robot_2": 8})
    assert team(still, infos) == {"robot_0": 3, "robot_2": 8}
    scores = _Returns(lambda o: {"robot_0": np.eye(9)[1], "robot_1": None, "robot_2": np.eye(9)[2]})
    assert scores(still, infos) == {"robot_0": 1, "robot_2": 2}


def test_policy_output_error_pickles_from_a_worker_process() -> None:
    import pickle

    from mrpp_agents.policies.output import PolicyOutputError

    error = pickle.loads(pickle.dumps(PolicyOutputError("T.scores()", "returned None")))
    assert isinstance(error, ValueError) and str(error) == "T.scores() returned None"


def test_uses_expert_labels_follows_wrappers() -> None:
    assert ExpertPolicy().uses_expert_labels
    assert SafeSequentialPolicy(ExpertPolicy()).uses_expert_labels
    toward = FunctionPolicy(lambda obs: ACTION_DIRECTIONS @ obs["goal"])
    assert not toward.uses_expert_labels
    assert not SafeSequentialPolicy(toward).uses_expert_labels
    assert not policy_from_object(lambda o, i: {}).uses_expert_labels


def test_load_policy_checks_the_device_first() -> None:
    import torch

    from mrpp_agents.policies.registry import load_policy
    from mrpp_agents.runs.runtime import check_device

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    with pytest.raises(ValueError, match=r"device='cuda' but CUDA is not available"):
        load_policy("geognn-pretrained", device="cuda")
    with pytest.raises(ValueError, match="must be a torch device"):
        check_device("gpu0")
    assert isinstance(Policy, type)
