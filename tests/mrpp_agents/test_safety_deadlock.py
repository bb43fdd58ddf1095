"""Tests of the hold accounting, the deadlock detector and the deadlock-free options of
mrpp_agents.policies.safety (issue 29, item 3)."""

from __future__ import annotations

import numpy as np
import pytest

import mrpp_env
from mrpp_agents.policies.deadlock import HOLD_COUNTS, Deadlock, find_deadlocks
from mrpp_agents.policies.protocol import FunctionPolicy, Policy, ranking
from mrpp_agents.policies.safety import RULES, SafeSequentialPolicy
from mrpp_env.geometry import ACTION_DIRECTIONS

EAST, NORTH, STOP = 0, 2, 8


def _toward_goal(obs) -> np.ndarray:
    """(9,) cosine of each move to the observed goal, stop 0: a robot that never moves
    away from its goal (stop ranks above every move with a negative cosine)."""
    goal = np.asarray(obs["goal"], dtype=np.float64)
    return ACTION_DIRECTIONS @ (goal / max(np.hypot(*goal), 1e-9))


def _layout(obstacles, starts, goals) -> tuple[mrpp_env.WorldLayout, mrpp_env.EnvConfig]:
    obstacles = np.asarray(obstacles, dtype=np.float64).reshape(-1, 5)
    config = mrpp_env.EnvConfig(n_robots=len(starts), n_obstacles=len(obstacles))
    layout = mrpp_env.WorldLayout(obstacles, np.asarray(starts, float), np.asarray(goals, float))
    return layout, config


# Two robots meet head-on in a corridor one robot wide (walls 0.6 m apart between x = 8
# and x = 12): neither may go forward, the walls forbid side steps, and backing away
# ranks below stop for a robot that never moves away from its goal.
CORRIDOR = _layout(
    [[10.0, 10.55, 4.0, 0.5, 0.0], [10.0, 9.45, 4.0, 0.5, 0.0]],
    [[8.5, 10.0], [11.5, 10.0]],
    [[14.0, 10.0], [6.0, 10.0]],
)


def _episode(layout, config, **options):
    env = mrpp_env.parallel_env(config)
    policy = SafeSequentialPolicy(FunctionPolicy(_toward_goal), config, **options)
    policy.reset()
    metrics = mrpp_env.run_episode(env, policy, options={"layout": layout})
    return metrics, policy.end_episode(), policy


# ------------------------------------------------------------------ holds
def test_hold_counters_are_consistent_on_a_random_world():
    config = mrpp_env.EnvConfig(map_type="complex", expert_labels=False)
    layout = mrpp_env.generate_world(config, np.random.default_rng(3))
    env = mrpp_env.parallel_env(config)
    rng = np.random.default_rng(0)

    class Noisy(Policy):
        def scores(self, observations, graph, infos):
            self.last = {
                a: _toward_goal(o) + rng.normal(0, 0.5, 9) for a, o in observations.items()
            }
            return self.last

    inner = Noisy()
    policy = SafeSequentialPolicy(inner, config)
    observations, infos = env.reset(options={"layout": layout})
    changed = stopped = 0
    for _ in range(40):
        if not env.agents:
            break
        actions = policy(observations, infos)
        for agent, action in actions.items():
            top = int(ranking(inner.last[agent])[0])
            changed += action != top
            stopped += action == STOP and top != STOP
        observations, _, _, _, infos = env.step(actions)
        observations = {a: observations[a] for a in env.agents}
        infos = {a: infos[a] for a in env.agents}
    report = policy.end_episode()
    assert set(policy.stats) == {"decisions", *RULES}  # the old keys, unchanged
    assert report["changed"] == changed > 0 and report["stopped"] == stopped
    assert report["decisions"] == policy.stats["decisions"]
    assert report["held_free"] == sum(report[f"held_free_{r}"] for r in RULES)
    assert report["held_free_static"] == 0  # rule 1 is its own hindsight test
    assert report["held_free"] <= report["changed"]
    assert report["stopped_free"] <= min(report["stopped"], report["held_free"])
    assert sum(report["held_free_by_robot"].values()) == report["held_free"]
    assert all(policy.execution_stats[k] == report[k] for k in HOLD_COUNTS)
    assert policy.execution_stats["episodes"] == 1


def test_held_free_counts_a_move_the_lower_priority_neighbour_cleared():
    """robot_0 follows robot_1 (0.5 m ahead, both heading east): rule 2 assumes robot_1
    stands still, so robot_0 may not go east; robot_1 then goes east too, so in
    hindsight robot_0's east move was safe."""
    layout, config = _layout(
        [[15.0, 15.0, 1.0, 0.5, 0.0]], [[5.0, 5.0], [5.5, 5.0]], [[18, 5], [18, 5]]
    )
    env = mrpp_env.parallel_env(config)
    observations, infos = env.reset(options={"layout": layout})
    policy = SafeSequentialPolicy(FunctionPolicy(_toward_goal), config)
    actions = policy(observations, infos)
    assert actions["robot_1"] == EAST and actions["robot_0"] != EAST
    assert policy.last_fired["robot_0"] == ("dynamic",)
    report = policy.end_episode()
    assert report["changed"] == 1 and report["held_free"] == report["held_free_dynamic"] == 1
    assert report["held_free_by_robot"] == {"robot_0": 1}


# --------------------------------------------------------------- deadlock
def test_find_deadlocks_keeps_only_groups_held_by_their_own_members():
    a, b, c, d = "robot_0", "robot_1", "robot_2", "robot_3"
    mutual = {a: frozenset({b}), b: frozenset({a})}
    # c waits on d, but d is not waiting: not a deadlock; c also lifts it from a
    waits = [{c: frozenset({d})}] * 3 + [{**mutual, c: frozenset({d})}] * 12
    assert find_deadlocks(waits, 10) == [Deadlock((a, b), 3)]
    assert find_deadlocks(waits, 13) == []  # shorter than the window
    # a chain into a cycle is one group; a separate pair is another
    chain = {c: frozenset({a}), **mutual, d: frozenset({"robot_4"}), "robot_4": frozenset({d})}
    groups = find_deadlocks([chain] * 10, 10)
    assert groups == [Deadlock((a, b, c), 0), Deadlock((d, "robot_4"), 0)]
    # one waiting member held by an outsider at one step breaks the whole group
    broken = [chain] * 9 + [{**chain, a: frozenset({b, "robot_9"})}]
    assert find_deadlocks(broken, 10) == [Deadlock((d, "robot_4"), 0)]
    with pytest.raises(ValueError, match="steps"):
        find_deadlocks(waits, 0)


def test_corridor_deadlocks_under_index_priority():
    metrics, report, _ = _episode(*CORRIDOR)
    assert metrics.success_rate == 0.0 and metrics.collisions_per_robot == 0.0
    assert report["deadlocked_robots"] == 2 and report["deadlock_groups"] == 1
    (group,) = report["deadlocks"]
    assert group["robots"] == ["robot_0", "robot_1"] and group["onset"] <= 5
    assert report["deadlocked_steps"] == 2 * (report["steps"] - group["onset"])
    # rotating the priority does not help: each is blocked by the other's position
    _, rotated, _ = _episode(*CORRIDOR, priority="rotate")
    assert rotated["deadlocked_robots"] == 2


@pytest.mark.parametrize("yield_after", [1, 4])
def test_yield_after_resolves_the_corridor(yield_after):
    metrics, report, policy = _episode(*CORRIDOR, yield_after=yield_after)
    assert metrics.success_rate == 1.0
    assert metrics.collisions_per_robot == 0.0
    assert report["deadlocked_robots"] == 0 and report["waiting"] > 0
    assert policy.execution_stats["deadlocked_robots"] == 0


@pytest.mark.parametrize(
    "options",
    [{}, {"priority": "rotate"}, {"yield_after": 2}, {"priority": "rotate", "yield_after": 1}],
)
def test_no_collisions_on_random_worlds(options):
    """Random scores on crowded worlds: the execution keeps every robot clear."""
    config = mrpp_env.EnvConfig(map_type="complex", n_robots=20, expert_labels=False)
    score_rng = np.random.default_rng(11)
    inner = FunctionPolicy(lambda obs: score_rng.normal(size=9))
    for k in range(2):
        layout = mrpp_env.generate_world(config, np.random.default_rng([5, k]))
        env = mrpp_env.parallel_env(config.replace(max_cycles=60))
        policy = SafeSequentialPolicy(inner, config, **options)
        policy.reset()
        metrics = mrpp_env.run_episode(env, policy, options={"layout": layout})
        assert metrics.collisions_per_robot == 0.0, (options, k)
        assert policy.stats["dynamic"] > 0


def test_options_are_validated():
    with pytest.raises(ValueError, match="priority"):
        SafeSequentialPolicy(FunctionPolicy(_toward_goal), priority="random")
    with pytest.raises(ValueError, match="yield_after"):
        SafeSequentialPolicy(FunctionPolicy(_toward_goal), yield_after=0)
    with pytest.raises(ValueError, match="deadlock_steps"):
        SafeSequentialPolicy(FunctionPolicy(_toward_goal), deadlock_steps=True)


def test_evaluation_reports_the_execution_per_map_and_in_total():
    pytest.importorskip("torch")
    from mrpp_agents.evaluation.closed_loop import evaluate

    result = evaluate("greedy", "complex", maps=2, progress=False)
    per_map = [r.execution for r in result.records]
    assert all(e is not None and e["steps"] == r.steps for e, r in zip(per_map, result.records))
    total = result.execution
    assert total["maps"] == 2
    assert total["decisions"] == sum(r.decisions for r in result.records)
    assert total["held_free"] == sum(e["held_free"] for e in per_map)
    data = result.to_json()
    assert data["execution"] == total and data["per_map"][0]["execution"] == per_map[0]
    assert "deadlocked" in result.table()
    raw = evaluate("greedy", "complex", maps=1, progress=False, safety=False)
    assert raw.execution is None and "execution" not in raw.to_json()
