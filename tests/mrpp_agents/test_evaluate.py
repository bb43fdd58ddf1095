"""Metric functions on hand-computed examples; closed-loop evaluation end to end."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from mrpp_env.metrics import (
    EpisodeRecord,
    all_success_rate,
    bootstrap_ci,
    collisions_per_robot,
    decision_latency_ms,
    flowtime_increase,
    makespan,
    paired_bootstrap_ci,
    success_rate,
    summarize,
)


def _record(reached, path, expert, collisions, steps, max_cycles=100, seconds=0.0, decisions=0):
    reached = np.asarray(reached, dtype=bool)
    reach_step = np.where(reached, np.arange(1, len(reached) + 1) * 10, -1)
    return EpisodeRecord(
        reached=reached,
        path_length=np.asarray(path, dtype=float),
        expert_length=np.asarray(expert, dtype=float),
        collisions=np.asarray(collisions),
        reach_step=reach_step,
        steps=steps,
        max_cycles=max_cycles,
        policy_seconds=seconds,
        decisions=decisions,
    )


A = _record(
    [1, 1, 0], [12.0, 10.0, 3.0], [10.0, 10.0, 6.0], [1, 0, 2], 100, seconds=1.0, decisions=250
)
B = _record([1, 1], [5.0, 8.0], [5.0, 4.0], [0, 0], 20, seconds=0.5, decisions=30)


def test_hand_computed_metrics() -> None:
    assert success_rate([A, B]) == pytest.approx(4 / 5)
    # successful robots: +20 %, 0 %, 0 %, +100 %  -> mean 30 %
    assert flowtime_increase([A, B], "success") == pytest.approx(0.30)
    # all robots also count A's failed robot at (3 - 6) / 6 = -50 %  -> mean 14 %
    assert flowtime_increase([A, B], "all") == pytest.approx((0.2 + 0 - 0.5 + 0 + 1.0) / 5)
    assert all_success_rate([A, B]) == pytest.approx(0.5)
    assert collisions_per_robot([A, B]) == pytest.approx(3 / 5)
    assert makespan([A, B]) == pytest.approx((100 + 20) / 2)  # A failed: max_cycles
    assert decision_latency_ms([A, B], "step") == pytest.approx(1e3 * 1.5 / 120)
    assert decision_latency_ms([A, B], "robot") == pytest.approx(1e3 * 1.5 / 280)
    with pytest.raises(ValueError, match="which"):
        flowtime_increase([A], "some")


def test_paired_bootstrap_cancels_shared_map_difficulty() -> None:
    # Ten maps of very different difficulty; the candidate reaches one more robot of
    # three on every map: the paired difference is exactly +1/3 on every resample.
    easy = [_record([1, 1, 0], [1, 1, 1], [1, 1, 1], [0, 0, 0], 50) for _ in range(5)]
    hard = [_record([0, 0, 0], [1, 1, 1], [1, 1, 1], [0, 0, 0], 100) for _ in range(5)]
    better_easy = [_record([1, 1, 1], [1, 1, 1], [1, 1, 1], [0, 0, 0], 50) for _ in range(5)]
    better_hard = [_record([1, 0, 0], [1, 1, 1], [1, 1, 1], [0, 0, 0], 100) for _ in range(5)]
    base, cand = easy + hard, better_easy + better_hard
    diff, lo, hi = paired_bootstrap_ci(base, cand, success_rate, samples=200)
    assert diff == pytest.approx(1 / 3)
    assert lo == pytest.approx(1 / 3) and hi == pytest.approx(1 / 3)
    # Unpaired intervals of the two are wide and overlap.
    assert (
        bootstrap_ci(cand, success_rate, samples=200)[0]
        < bootstrap_ci(base, success_rate, samples=200)[1]
    )
    # Swapping the roles flips the sign; unequal lengths are an error.
    assert paired_bootstrap_ci(cand, base, success_rate, samples=50)[0] == pytest.approx(-1 / 3)
    with pytest.raises(ValueError, match="equal length"):
        paired_bootstrap_ci(base, cand[:-1], success_rate)


def test_bootstrap_interval_brackets_and_is_seeded() -> None:
    records = [A, B] * 5
    lo, hi = bootstrap_ci(records, success_rate, seed=1)
    assert lo <= success_rate(records) <= hi
    assert (lo, hi) == bootstrap_ci(records, success_rate, seed=1)
    assert bootstrap_ci([A] * 4, success_rate) == pytest.approx((2 / 3, 2 / 3))
    summary = summarize(records, samples=200)
    assert set(summary) >= {"success_rate", "flowtime_increase_success", "all_success_rate"}


def test_expert_evaluation_and_paired_worlds(tmp_path) -> None:
    pytest.importorskip("torch")
    from mrpp_agents.evaluation.closed_loop import evaluate
    from mrpp_agents.evaluation.worlds import evaluation_layouts
    from mrpp_env import EnvConfig

    result = evaluate("expert", map_type="complex", maps=4, seed=3, progress=False, out=tmp_path)
    s = result.summary
    assert s["success_rate"]["value"] >= 0.95
    assert 0.0 <= s["flowtime_increase_success"]["value"] < 0.1  # 8-direction moves only
    assert s["success_rate"]["ci_low"] <= s["success_rate"]["value"] <= s["success_rate"]["ci_high"]
    again = evaluate("expert", map_type="complex", maps=4, seed=3, workers=2, progress=False)
    assert again.summary["success_rate"] == s["success_rate"]
    assert [r.path_length.tolist() for r in again.records] == [
        r.path_length.tolist() for r in result.records
    ]
    data = json.loads((tmp_path / "evaluation.json").read_text())
    assert data["maps"] == 4 and len(data["per_map"]) == 4
    # identical worlds for every policy of the same seed; other seeds differ
    cfg = EnvConfig(map_type="complex")
    assert evaluation_layouts(cfg, 2, seed=3) == evaluation_layouts(cfg, 2, seed=3)
    assert evaluation_layouts(cfg, 1, seed=3) != evaluation_layouts(cfg, 1, seed=4)


def test_evaluate_cli_rejects_unknown_policy(capsys) -> None:
    pytest.importorskip("torch")
    from mrpp_agents.cli import main

    assert main(["evaluate", "--policy", "no-such-run", "--maps", "1"]) == 2
    err = capsys.readouterr().err
    assert "argument --policy: policy must be expert, greedy, greedy-safe, cnn-pretrained" in err
    assert "a run directory, FILE.py:ATTR or MODULE:ATTR; got 'no-such-run'" in err


def test_unknown_pretrained_name_is_a_clear_error() -> None:
    pytest.importorskip("torch")
    from mrpp_agents.policies.pretrained import pretrained_path

    with pytest.raises(ValueError, match="unknown pretrained policy 'resnet'"):
        pretrained_path("resnet")


@pytest.mark.parametrize("name", ["cnn-pretrained", "geognn-pretrained"])
def test_shipped_pretrained_policies_load_and_act(name) -> None:
    pytest.importorskip("torch")
    import mrpp_env
    from mrpp_agents import load_policy
    from mrpp_agents.policies.pretrained import pretrained_path

    metrics = json.loads((pretrained_path(name) / "test_metrics.json").read_text())
    assert metrics["test_accuracy"] > 0.5  # far above chance (1/8 directions)
    policy = load_policy(name)
    env = mrpp_env.parallel_env(expert_labels=False)
    obs, infos = env.reset(seed=0)
    actions = policy(obs, infos)
    assert set(actions) == set(env.agents) and all(0 <= a <= 8 for a in actions.values())


# ------------------------------------------------------------- custom policies


SMALL = {"n_robots": 3, "n_obstacles": 5}


class TowardGoal:
    """Team-function policy (module level: picklable, importable by worker processes)."""

    def __call__(self, observations, infos):
        from mrpp_env.geometry import ACTION_DIRECTIONS

        return {
            a: ACTION_DIRECTIONS @ np.asarray(o["goal"], float) for a, o in observations.items()
        }


def _scores_policy():
    from mrpp_agents.policies.protocol import Policy

    class GoalScores(Policy):
        name = "goal-scores"

        def __init__(self):
            self.threads = []

        def scores(self, observations, graph, infos):
            import torch

            self.threads.append(torch.get_num_threads())
            return TowardGoal()(observations, infos)

    return GoalScores()


def _small(**kwargs):
    import mrpp_env

    base = dict(maps=2, seed=1, base_config=mrpp_env.EnvConfig(**SMALL), progress=False)
    return {**base, **kwargs}


def test_evaluate_takes_a_policy_object_and_a_team_function() -> None:
    torch = pytest.importorskip("torch")
    from mrpp_agents.evaluation.closed_loop import evaluate
    from mrpp_agents.policies.protocol import FunctionPolicy

    before = torch.get_num_threads()
    policy = _scores_policy()
    result = evaluate(policy, threads=1, **_small())
    assert result.policy == "goal-scores" and result.safety is True and result.notes == ()
    assert policy.threads and set(policy.threads) == {1}  # one torch thread while it ran
    assert torch.get_num_threads() == before  # restored
    s = result.summary["success_rate"]
    assert 0.0 <= s["ci_low"] <= s["value"] <= s["ci_high"] <= 1.0
    # the same scores as a team function, and per robot: the same episodes
    same = evaluate(TowardGoal(), **_small())
    per_robot = FunctionPolicy(lambda obs: TowardGoal()({"r": obs}, {})["r"])
    again = evaluate(per_robot, **_small())
    for other in (same, again):
        assert [r.path_length.tolist() for r in other.records] == [
            r.path_length.tolist() for r in result.records
        ]
    # raw, without the safety layer, it drives into things at least as often
    raw = evaluate(TowardGoal(), safety=False, **_small())
    assert raw.safety is False and not raw.notes
    assert (
        raw.summary["collisions_per_robot"]["value"]
        >= result.summary["collisions_per_robot"]["value"]
    )


def test_expert_is_never_wrapped_and_says_so(tmp_path) -> None:
    pytest.importorskip("torch")
    from mrpp_agents.evaluation.closed_loop import evaluate

    result = evaluate("expert", out=tmp_path, **_small())
    assert result.safety is False and result.safety_requested is True
    assert result.expert_labels is True
    assert "never wrapped" in result.notes[0] and "never wrapped" in result.table()
    data = json.loads((tmp_path / "evaluation.json").read_text())
    assert data["safety"] is False and data["safety_requested"] is True
    assert "never wrapped" in data["notes"][0]
    assert evaluate("expert", safety=False, **_small()).notes == ()


def test_workers_get_picklable_policy_objects_with_identical_results() -> None:
    pytest.importorskip("torch")
    from mrpp_agents.evaluation.closed_loop import evaluate

    one = evaluate(TowardGoal(), **_small(maps=3))
    two = evaluate(TowardGoal(), workers=2, **_small(maps=3))
    assert two.workers == 2 and not two.notes
    assert [r.path_length.tolist() for r in two.records] == [
        r.path_length.tolist() for r in one.records
    ]


class _ParentOnly(TowardGoal):
    """Pickles, but refuses to be unpickled in another process."""

    def __init__(self):
        import os

        self.pid = os.getpid()

    def __setstate__(self, state):
        import os

        if state["pid"] != os.getpid():
            raise RuntimeError("only in the parent")
        self.__dict__.update(state)


def test_unpicklable_policy_falls_back_to_one_process() -> None:
    pytest.importorskip("torch")
    from mrpp_agents.evaluation.closed_loop import evaluate
    from mrpp_agents.policies.protocol import FunctionPolicy

    reference = evaluate(TowardGoal(), **_small())
    lam = FunctionPolicy(lambda obs: TowardGoal()({"r": obs}, {})["r"])
    with pytest.warns(RuntimeWarning, match="could not be sent to worker processes"):
        result = evaluate(lam, workers=2, **_small())
    assert result.workers == 1 and "this one process" in result.notes[0]
    with pytest.warns(RuntimeWarning, match="could not unpickle"):
        late = evaluate(_ParentOnly(), workers=2, **_small())
    assert late.workers == 1
    for other in (result, late):
        assert [r.path_length.tolist() for r in other.records] == [
            r.path_length.tolist() for r in reference.records
        ]


def test_bad_evaluate_arguments_name_the_argument() -> None:
    pytest.importorskip("torch")
    from mrpp_agents.evaluation.closed_loop import evaluate

    for kwargs, needle in (
        ({"seed": -1}, "evaluate.seed must be an integer >= 0, got -1"),
        ({"maps": 0}, "evaluate.maps must be an integer >= 1, got 0"),
        ({"workers": True}, "evaluate.workers"),
        ({"map_type": "hard"}, "evaluate.map_type must be one of"),
        ({"threads": 0}, "evaluate.threads"),
        ({"gif": 1}, "evaluate.gif=1 needs an output folder"),
    ):
        with pytest.raises(ValueError, match=needle):
            evaluate("expert", **{"maps": 1, **kwargs})


def test_cli_evaluates_a_policy_file_and_a_module_attribute(tmp_path, capsys) -> None:
    pytest.importorskip("torch")
    from mrpp_agents.cli import main

    source = tmp_path / "my_policy.py"
    source.write_text(
        "import numpy as np\n"
        "from mrpp_agents.policies.protocol import Policy\n"
        "from mrpp_env.geometry import ACTION_DIRECTIONS\n"
        "class Toward(Policy):\n"
        "    name = 'toward'\n"
        "    def __init__(self, config):\n"
        "        self.config = config\n"
        "    def scores(self, observations, graph, infos):\n"
        "        return {a: ACTION_DIRECTIONS @ np.asarray(o['goal'], float)\n"
        "                for a, o in observations.items()}\n"
        "def make(config):\n"
        "    return Toward(config)\n"
    )
    env = ["--env", "n_robots=3", "--env", "n_obstacles=5", "--maps", "2"]
    out = tmp_path / "ev"
    assert main(["evaluate", "--policy", f"{source}:make", *env, "--out", str(out)]) == 0
    data = json.loads((out / "evaluation.json").read_text())
    assert data["policy"] == f"{source}:make" and data["safety"] is True
    assert len(data["per_map"]) == 2 and len(data["per_map"][0]["reached"]) == 3
    assert "success_rate" in capsys.readouterr().out
    # a factory spec reaches worker processes too (each rebuilds it)
    assert main(["evaluate", "--policy", f"{source}:make", *env, "--workers", "2"]) == 0
    assert main(["evaluate", "--policy", "mrpp_agents.policies.protocol:ExpertPolicy", *env]) == 0
    assert "never wrapped" in capsys.readouterr().out
    assert main(["evaluate", "--policy", f"{source}:nope", *env]) == 2
    assert "argument --policy" in capsys.readouterr().err


BAD_POLICY_FILE = """
from mrpp_agents.policies.protocol import Policy

def extra(observations, infos):
    return {**{a: 8 for a in observations}, "robot_99": 3}

class NoScores(Policy):
    def scores(self, observations, graph, infos):
        return None
"""


def test_cli_names_the_policy_and_method_on_a_bad_return(tmp_path, capsys) -> None:
    pytest.importorskip("torch")
    from mrpp_agents.cli import main

    source = tmp_path / "bad_policy.py"
    source.write_text(BAD_POLICY_FILE)
    env = ["--env", "n_robots=3", "--env", "n_obstacles=0", "--maps", "1"]
    out = tmp_path / "ev"
    assert main(["evaluate", "--policy", f"{source}:extra", *env, "--out", str(out)]) == 2
    line = capsys.readouterr().err.splitlines()[-1]  # one line, after the progress bar
    assert line.startswith(f"mrpp: error: argument --policy: policy '{source}:extra': ")
    assert "team function 'extra' returned an action (an int 0..8) or (9,) scores for " in line
    assert "unknown agent(s) ['robot_99'] (the first: 3); the live agents are ['robot_0'," in line
    assert not (out / "evaluation.json").exists()
    for safety in ("on", "off"):  # on: through the safety layer, off: through Policy.act
        assert main(["evaluate", "--policy", f"{source}:NoScores", *env, "--safety", safety]) == 2
        line = capsys.readouterr().err.splitlines()[-1]
        assert line.endswith(
            f"policy '{source}:NoScores': NoScores.scores() returned None, "
            "not a dict agent -> (9,) scores"
        )


def test_evaluate_checks_the_actions_of_a_policy_that_overrides_call() -> None:
    pytest.importorskip("torch")
    from mrpp_agents.evaluation.closed_loop import evaluate
    from mrpp_agents.policies.protocol import Policy

    class OwnCall(Policy):
        def scores(self, observations, graph, infos):
            raise AssertionError("never called")

        def __call__(self, observations, infos):
            return {**dict.fromkeys(observations, 8), "robot_99": 3}

    with pytest.raises(ValueError, match=r"^OwnCall\.__call__\(\) returned an action \(an int"):
        evaluate(OwnCall(), safety=False, **_small(maps=1))


def test_evaluate_help_says_a_policy_file_is_run(capsys) -> None:
    pytest.importorskip("torch")
    from mrpp_agents.cli import main

    assert main(["evaluate", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "FILE.py:ATTR imports and runs FILE.py" in text
    assert "in every worker: use only files you trust" in text


def test_progress_advances_every_team_step() -> None:
    pytest.importorskip("torch")
    import mrpp_env
    from mrpp_agents.evaluation.workers import Progress as _Progress
    from mrpp_agents.evaluation.worlds import evaluation_layouts, run_on_layouts
    from mrpp_agents.policies.protocol import ExpertPolicy

    config = mrpp_env.EnvConfig(**SMALL)
    steps, episodes = [], []
    records = run_on_layouts(
        ExpertPolicy(),
        config,
        evaluation_layouts(config, 2, seed=1),
        on_step=lambda: steps.append(1),
        on_episode=episodes.append,
    )
    assert len(steps) == sum(r.steps for r in records) and episodes == records
    text = io.StringIO()
    bar = _Progress(maps=2, max_cycles=config.max_cycles, label="x", enabled=True, file=text)
    for _ in range(records[0].steps):
        bar.step()
    assert bar.bar.n == pytest.approx(records[0].steps / config.max_cycles)
    bar.episode(records[0])  # an early finish counts the rest of the map
    assert bar.bar.n == pytest.approx(1.0)
    bar.bar.refresh()
    assert "1.0/2 maps" in text.getvalue() and "done=1 sr=" in text.getvalue()
