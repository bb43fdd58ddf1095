"""Tests of mrpp_agents.policies.protocol (the policy protocol) and mrpp_agents.policies.safety (§IV-E)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import mrpp_env
from mrpp_agents.policies.protocol import (
    ExpertPolicy,
    FunctionPolicy,
    Policy,
    TorchPolicy,
    ranking,
)
from mrpp_agents.policies.safety import SafeSequentialPolicy
from mrpp_env.geometry import ACTION_DIRECTIONS
from mrpp_env.planner import move_collides

EAST, NORTH, WEST, STOP = 0, 2, 4, 8


# ----------------------------------------------------------------- helpers
def _toward(vector) -> np.ndarray:
    """(9,) graded scores: cosine of each move to ``vector`` (stop 0)."""
    v = np.asarray(vector, dtype=np.float64)
    return ACTION_DIRECTIONS @ (v / max(np.hypot(*v), 1e-9))


def _wall_seeker(obs) -> np.ndarray:
    """Prefer driving at the nearest lidar hit (graded by direction), stop last."""
    lidar = np.asarray(obs["lidar"], dtype=np.float64)
    k = int(np.argmin(lidar))
    angle = 2 * math.pi * k / len(lidar)
    scores = _toward([math.cos(angle), math.sin(angle)])
    scores[STOP] = -10.0
    return scores


def _goal_seeker(obs) -> np.ndarray:
    return _toward(obs["goal"])


def _layout_env(obstacles, starts, goals):
    obstacles = np.asarray(obstacles, dtype=np.float64).reshape(-1, 5)
    env = mrpp_env.parallel_env(n_robots=len(starts), n_obstacles=len(obstacles))
    layout = mrpp_env.WorldLayout(obstacles, np.asarray(starts, float), np.asarray(goals, float))
    observations, infos = env.reset(options={"layout": layout})
    return env, layout, observations, infos


def _check_static_safety(env, policy, observations, infos, steps):
    """Step ``env`` with ``policy``; assert no chosen move hits an obstacle or a wall."""
    cfg = env.config
    obstacles = env.layout.obstacles
    for _ in range(steps):
        if not env.agents:
            break
        actions = policy(observations, infos)
        assert sorted(actions) == sorted(env.agents)
        ids = [env.possible_agents.index(a) for a in env.agents]
        blocked = move_collides(
            env.positions[ids], obstacles, cfg.arena_size, cfg.robot_radius, cfg.l_step
        )
        for row, agent in enumerate(env.agents):
            assert not blocked[row, actions[agent]], (agent, actions[agent], env.num_steps)
        observations, _, _, _, infos = env.step(actions)
        observations = {a: observations[a] for a in env.agents}  # live agents only
        infos = {a: infos[a] for a in env.agents}


# ------------------------------------------------------------ policy protocol
def test_act_is_argmax_with_ties_to_lowest_index():
    class Fixed(Policy):
        def scores(self, observations, graph, infos):
            return {a: np.array([0, 3, 3, 1, 0, 0, 0, 0, 3.0]) for a in observations}

    env = mrpp_env.parallel_env(n_robots=3, n_obstacles=2)
    observations, infos = env.reset(seed=1)
    assert Fixed()(observations, infos) == dict.fromkeys(env.agents, 1)
    assert ranking(np.array([0, 3, 3, 1, 0, 0, 0, 0, 3.0]))[:4].tolist() == [1, 2, 8, 3]


def test_function_policy_validates_scores():
    env = mrpp_env.parallel_env(n_robots=2, n_obstacles=1)
    observations, infos = env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(9,\)"):
        FunctionPolicy(lambda obs: np.zeros(8))(observations, infos)
    with pytest.raises(ValueError, match="NaN"):
        FunctionPolicy(lambda obs: np.full(9, np.nan))(observations, infos)
    actions = FunctionPolicy(_goal_seeker)(observations, infos)
    for agent, action in actions.items():
        assert action == int(np.argmax(_toward(observations[agent]["goal"])))


def test_expert_policy_reaches_goals():
    cfg = mrpp_env.EnvConfig()
    layout = mrpp_env.generate_world(cfg, np.random.default_rng(0))
    env = mrpp_env.parallel_env(cfg)
    metrics = mrpp_env.run_episode(env, ExpertPolicy(), options={"layout": layout})
    assert metrics.success_rate >= 0.9


def test_expert_policy_needs_labels():
    env = mrpp_env.parallel_env(n_robots=2, n_obstacles=1, expert_labels=False)
    observations, infos = env.reset(seed=0)
    with pytest.raises(ValueError, match="expert_labels=True"):
        ExpertPolicy()(observations, infos)
    labelled = {a: {"expert_action": 11} for a in observations}
    with pytest.raises(ValueError, match="outside 0..8"):
        ExpertPolicy()(observations, labelled)


def test_torch_policy_matches_module_argmax():
    torch = pytest.importorskip("torch")

    class StandIn(torch.nn.Module):
        """Same signature as PolicyNet: conv features + mean of edge-weighted messages."""

        def __init__(self):
            super().__init__()
            self.conv = torch.nn.Conv2d(3, 4, 3, padding=1)
            self.edge = torch.nn.Linear(2, 4)
            self.head = torch.nn.Linear(8, 9)
            self.dropout = torch.nn.Dropout(0.9)  # would break determinism in train mode
            self.calls = []

        def forward(self, local_map, edge_index, edge_attr):
            self.calls.append((local_map.dtype, edge_index.dtype, edge_attr.dtype, self.training))
            h = self.conv(local_map).mean(dim=(2, 3))  # (n, 4)
            msg = h[edge_index[0]] * self.edge(edge_attr)  # (E, 4)
            agg = torch.zeros_like(h).index_add_(0, edge_index[1], msg)
            return self.head(self.dropout(torch.cat([h, agg], dim=1)))

    torch.manual_seed(0)
    net = StandIn()
    net.train()
    env = mrpp_env.parallel_env(n_robots=15, n_obstacles=5, placement="grid")
    observations, infos = env.reset(seed=3)
    policy = TorchPolicy(net)
    actions = policy(observations, infos)
    assert sorted(actions) == sorted(env.agents)
    graph = mrpp_env.graph_from_observations(observations, env.possible_agents)
    assert graph.num_edges > 0
    net.eval()
    with torch.no_grad():
        logits = net(
            torch.as_tensor(np.stack([observations[a]["local_map"] for a in graph.agents])),
            torch.as_tensor(graph.edge_index),
            torch.as_tensor(graph.edge_attr),
        ).numpy()
    assert actions == {a: int(np.argmax(logits[k])) for k, a in enumerate(graph.agents)}
    scores = policy.scores(observations, graph, infos)
    for k, agent in enumerate(graph.agents):
        np.testing.assert_allclose(scores[agent], logits[k], rtol=1e-6)
    assert net.calls[0] == (torch.float32, torch.int64, torch.float32, False)
    net.train()
    policy(observations, infos)
    assert net.training  # mode restored


# ---------------------------------------------------------- rule 1: static
# [cx, cy, length, width, angle]: a wall just east of a robot at (5, 5), a corridor, a
# diagonal wall, and the arena corner.
STATIC_LAYOUTS = {
    "wall-east": ([[5.6, 5.0, 3.0, 0.5, math.pi / 2]], [[5.0, 5.0]], [[15.0, 15.0]]),
    "corridor": (
        [[10.0, 10.55, 4.0, 0.5, 0.0], [10.0, 9.45, 4.0, 0.5, 0.0]],
        [[10.0, 10.0]],
        [[3.0, 3.0]],
    ),
    "diagonal": ([[6.0, 6.0, 3.0, 0.5, math.pi / 4]], [[5.5, 6.6]], [[15.0, 3.0]]),
    "corner": ([[10.0, 10.0, 1.0, 0.5, 0.0]], [[0.3, 0.3]], [[15.0, 15.0]]),
}


@pytest.mark.parametrize("name", sorted(STATIC_LAYOUTS))
def test_static_rule_never_drives_into_obstacles(name):
    env, layout, observations, infos = _layout_env(*STATIC_LAYOUTS[name])
    cfg = env.config
    top = FunctionPolicy(_wall_seeker)(observations, infos)["robot_0"]
    assert move_collides(env.positions, layout.obstacles, cfg.arena_size, 0.2, 0.5)[0, top]
    policy = SafeSequentialPolicy(FunctionPolicy(_wall_seeker), cfg)
    _check_static_safety(env, policy, observations, infos, steps=25)
    assert policy.stats["static"] >= 1
    assert policy.stats["decisions"] == env.num_steps


def test_static_rule_off_lets_the_wall_move_through():
    env, layout, observations, infos = _layout_env(*STATIC_LAYOUTS["wall-east"])
    cfg = env.config
    policy = SafeSequentialPolicy(FunctionPolicy(_wall_seeker), cfg, static=False)
    action = policy(observations, infos)["robot_0"]
    assert action == EAST
    assert move_collides(env.positions, layout.obstacles, cfg.arena_size, 0.2, 0.5)[0, EAST]
    assert policy.stats["static"] == 0
    _, _, _, _, infos = env.step({"robot_0": action})
    assert infos["robot_0"]["collided"]


@pytest.mark.parametrize("map_type", ["simple", "complex"])
def test_random_and_wall_seeking_scores_never_collide_with_obstacles(map_type):
    cfg = mrpp_env.EnvConfig(map_type=map_type, expert_labels=False)
    rng = np.random.default_rng(42)
    layouts = [mrpp_env.generate_world(cfg, rng) for _ in range(2)]
    score_rng = np.random.default_rng(7)
    random_scores = FunctionPolicy(lambda obs: score_rng.normal(size=9))
    for inner in (random_scores, FunctionPolicy(_wall_seeker)):
        for layout in layouts:
            env = mrpp_env.parallel_env(cfg)
            observations, infos = env.reset(options={"layout": layout})
            policy = SafeSequentialPolicy(inner, cfg)
            _check_static_safety(env, policy, observations, infos, steps=60)
            assert policy.stats["static"] > 0


def test_wrapper_scores_argmax_is_the_safe_action():
    env, _, observations, infos = _layout_env(*STATIC_LAYOUTS["wall-east"])
    policy = SafeSequentialPolicy(FunctionPolicy(_wall_seeker), env.config)
    graph = mrpp_env.graph_from_observations(observations, env.possible_agents)
    scores = policy.scores(observations, graph, infos)["robot_0"]
    assert policy.last_fired["robot_0"] == ("static",)
    assert scores[EAST] == -np.inf
    assert np.isfinite(scores[int(np.argmax(scores))])


# --------------------------------------------------------- rule 2: dynamic
@pytest.mark.parametrize("west_mover", [0, 1])
def test_dynamic_rule_lower_priority_yields(west_mover):
    """Two robots 1 m apart both head for the cell between them: the higher index yields."""
    starts = [[6.0, 5.0], [5.0, 5.0]] if west_mover == 0 else [[5.0, 5.0], [6.0, 5.0]]
    goals = [[1.0, 5.0], [15.0, 5.0]] if west_mover == 0 else [[15.0, 5.0], [1.0, 5.0]]
    env, _, observations, infos = _layout_env([[15.0, 15.0, 1.0, 0.5, 0.0]], starts, goals)
    wanted = {"robot_0": WEST if west_mover == 0 else EAST}
    wanted["robot_1"] = EAST if west_mover == 0 else WEST
    assert FunctionPolicy(_goal_seeker)(observations, infos) == wanted

    policy = SafeSequentialPolicy(FunctionPolicy(_goal_seeker), env.config)
    actions = policy(observations, infos)
    assert actions["robot_0"] == wanted["robot_0"]  # priority keeps its move
    assert actions["robot_1"] != wanted["robot_1"]  # the lower priority yields
    assert policy.last_fired == {"robot_0": (), "robot_1": ("dynamic",)}
    assert policy.stats["dynamic"] == 1
    _, _, _, _, infos = env.step(actions)
    assert not any(info["collided"] for info in infos.values())
    p = env.positions
    assert np.hypot(*(p[0] - p[1])) >= 2 * env.config.robot_radius + 0.05 - 1e-6

    # Switched off, both drive into the same cell.
    observations, infos = env.reset(options={"layout": env.layout})
    off = SafeSequentialPolicy(FunctionPolicy(_goal_seeker), env.config, dynamic=False)
    actions = off(observations, infos)
    assert actions == wanted
    assert off.stats["dynamic"] == 0
    _, _, _, _, infos = env.step(actions)
    assert any(info["collided"] for info in infos.values())


def test_dynamic_rule_head_on_episode_has_no_collisions():
    starts, goals = [[4.0, 10.0], [16.0, 10.0]], [[16.0, 10.0], [4.0, 10.0]]
    env, layout, _, _ = _layout_env([[10.0, 2.0, 1.0, 0.5, 0.0]], starts, goals)
    policy = SafeSequentialPolicy(FunctionPolicy(_goal_seeker), env.config)
    metrics = mrpp_env.run_episode(env, policy, options={"layout": layout})
    assert metrics.success_rate == 1.0
    assert metrics.collisions_per_robot == 0.0
    assert policy.stats["dynamic"] >= 1


# ------------------------------------------------------------ rule 3: loops
class EastWest(Policy):
    """Alternates: prefers east on even calls, west on odd calls (graded scores)."""

    def __init__(self):
        self.calls = 0

    def reset(self):
        self.calls = 0

    def scores(self, observations, graph, infos):
        vector = [1.0, 0.0] if self.calls % 2 == 0 else [-1.0, 0.0]
        self.calls += 1
        return {a: _toward(vector) for a in observations}


def _trajectory(policy, steps=12):
    env, layout, observations, infos = _layout_env(
        [[18.0, 18.0, 1.0, 0.5, 0.0]], [[10.0, 10.0]], [[2.0, 18.0]]
    )
    policy.reset()
    path = [env.positions[0]]
    for _ in range(steps):
        observations, _, _, _, infos = env.step(policy(observations, infos))
        path.append(env.positions[0])
    return np.array(path)


def test_loop_rule_stops_reciprocating():
    path = _trajectory(SafeSequentialPolicy(EastWest(), loops=False))
    np.testing.assert_allclose(path[2::2], path[[0] * len(path[2::2])], atol=1e-6)

    policy = SafeSequentialPolicy(EastWest())
    path = _trajectory(policy)
    assert policy.stats["loops"] >= 1
    for t in range(1, len(path)):
        recent = path[max(0, t - 1 - 4) : t - 1]  # the 4 positions before the last one
        if len(recent):
            assert np.hypot(*(recent - path[t]).T).min() >= 0.1, t
    assert np.hypot(*(path[-1] - path[0])) > 1.0  # it made progress instead


def test_loop_memory_resets_between_episodes():
    policy = SafeSequentialPolicy(EastWest())
    _trajectory(policy, steps=6)
    fired = policy.stats["loops"]
    assert fired >= 1
    policy.reset()
    assert policy.stats["loops"] == fired  # reset() keeps the counts ...
    policy.reset_stats()
    assert policy.stats == {"decisions": 0, "static": 0, "dynamic": 0, "loops": 0}
    # ... and a forgotten reset() is harmless: path_length 0 restarts the odometry.
    env, _, observations, infos = _layout_env(
        [[18.0, 18.0, 1.0, 0.5, 0.0]], [[10.0, 10.0]], [[2.0, 18.0]]
    )
    policy.policy.calls = 1  # wants west first
    assert policy(observations, infos) == {"robot_0": WEST}
    assert policy.stats["loops"] == 0


def test_torch_policy_leaves_an_eval_mode_module_alone():
    """No per-step mode toggling of an eval-mode network (it cost ~2 ms per team step);
    a module in train mode runs in eval mode and is switched back."""
    torch = pytest.importorskip("torch")

    class Counting(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.head = torch.nn.Linear(3, 9)
            self.toggles = 0
            self.modes = []

        def train(self, mode=True):
            self.toggles += 1
            return super().train(mode)

        def forward(self, local_map, edge_index, edge_attr):
            self.modes.append(self.training)
            return self.head(local_map.mean(dim=(2, 3)))

    env = mrpp_env.parallel_env(n_robots=3, n_obstacles=5, expert_labels=False)
    observations, infos = env.reset(seed=0)
    net = Counting().eval()
    policy = TorchPolicy(net)
    net.toggles = 0
    for _ in range(3):
        policy(observations, infos)
    assert net.toggles == 0 and net.modes == [False] * 3
    net.train()
    net.toggles = 0
    policy(observations, infos)
    assert net.modes[-1] is False and net.training is True and net.toggles == 2


def test_wrapper_rejects_plain_functions():
    with pytest.raises(ValueError, match="FunctionPolicy"):
        SafeSequentialPolicy(lambda o, i: {})
    with pytest.raises(ValueError, match="loop_window"):
        SafeSequentialPolicy(ExpertPolicy(), loop_window=0)


def test_plug_in_example_runs():
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "examples" / "plug_in_policy.py"
    result = subprocess.run(
        [sys.executable, str(script), "--maps", "1"],
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    assert "safe toward-goal: success" in result.stdout
    assert "safety rules fired" in result.stdout
