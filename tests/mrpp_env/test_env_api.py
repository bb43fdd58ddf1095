"""PettingZoo conformance, determinism, spaces, pickling, registration and bad input."""

from __future__ import annotations

import hashlib
import pickle
import types
import warnings

import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    state_test,
)

import mrpp_env
from mrpp_env import EnvConfig, WorldLayout

SETTINGS = [
    pytest.param("simple", "random", id="simple-random"),
    pytest.param("simple", "grid", id="simple-grid"),
    pytest.param("complex", "random", id="complex-random"),
    pytest.param("complex", "grid", id="complex-grid"),
]


def _factory(map_type: str, placement: str, **extra):
    def parallel(**kw):
        return mrpp_env.parallel_env(map_type=map_type, placement=placement, **{**extra, **kw})

    def aec(**kw):
        return mrpp_env.env(map_type=map_type, placement=placement, **{**extra, **kw})

    return parallel, aec


@pytest.mark.parametrize(("map_type", "placement"), SETTINGS)
def test_pettingzoo_checkers(map_type: str, placement: str) -> None:
    parallel, aec = _factory(map_type, placement, max_cycles=30)
    parallel_api_test(parallel(), num_cycles=60)
    api_test(aec(), num_cycles=60)
    parallel_seed_test(parallel, num_cycles=40)
    state_test(aec(), parallel())
    max_cycles_test(types.SimpleNamespace(parallel_env=parallel, env=aec))


@pytest.mark.parametrize(("map_type", "placement"), SETTINGS)
def test_render_checker(map_type: str, placement: str) -> None:
    _, aec = _factory(map_type, placement, max_cycles=10)
    render_test(aec)


def _random_rollout(env, seed: int, steps: int):
    """Per step: (observations, rewards, terminations, truncations, infos)."""
    record = []
    obs, infos = env.reset(seed=seed)
    record.append((obs, infos))
    rng = np.random.default_rng(seed + 1)
    for _ in range(steps):
        if not env.agents:
            break
        actions = {a: int(rng.integers(9)) for a in env.agents}
        record.append(env.step(actions))
    return record


def _assert_same(a, b, where: str = "") -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            _assert_same(a[k], b[k], f"{where}/{k}")
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and np.array_equal(a, b), where
    else:
        assert a == b or (a != a and b != b), f"{where}: {a!r} != {b!r}"


def test_whole_episode_is_deterministic() -> None:
    first = _random_rollout(mrpp_env.parallel_env(map_type="complex"), seed=7, steps=100)
    second = _random_rollout(mrpp_env.parallel_env(map_type="complex"), seed=7, steps=100)
    assert len(first) == 101
    _assert_same(first, second)
    other = _random_rollout(mrpp_env.parallel_env(map_type="complex"), seed=8, steps=3)
    assert not np.array_equal(first[0][0]["robot_0"]["lidar"], other[0][0]["robot_0"]["lidar"])


@pytest.mark.parametrize(("map_type", "placement"), SETTINGS)
def test_every_observation_lies_in_its_space(map_type: str, placement: str) -> None:
    env = mrpp_env.parallel_env(map_type=map_type, placement=placement)
    for step in _random_rollout(env, seed=3, steps=100):
        observations = step[0]
        for agent, obs in observations.items():
            space = env.observation_space(agent)
            for key, value in obs.items():
                assert value.dtype == np.float32, key
                assert space[key].contains(value), (agent, key, value.min(), value.max())
            assert space.contains(obs)
        assert env.state_space.contains(env.state())


def test_expert_episode_in_space_and_mostly_successful() -> None:
    env = mrpp_env.parallel_env(map_type="complex")
    metrics = mrpp_env.run_episode(env, seed=11)
    assert metrics.success_rate >= 0.8
    assert metrics.flowtime_increase_success >= -1e-6  # nobody beats the geodesic


def test_pickle_round_trip_continues_identically() -> None:
    env = mrpp_env.parallel_env()
    env.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(5):
        env.step({a: int(rng.integers(9)) for a in env.agents})
    clone = pickle.loads(pickle.dumps(env))
    actions = [{a: int(rng.integers(9)) for a in env.agents} for _ in range(10)]
    for act in actions:
        live = [a for a in act if a in env.agents]
        _assert_same(env.step({a: act[a] for a in live}), clone.step({a: act[a] for a in live}))


def test_registered_with_pettingzoo() -> None:
    par = pettingzoo.make("parallel", mrpp_env.ENV_ID, n_obstacles=10, max_cycles=5)
    assert isinstance(par, mrpp_env.MRPPParallelEnv)
    assert par.config.n_obstacles == 10 and par.config.max_cycles == 5
    aec = pettingzoo.make("aec", mrpp_env.ENV_ID)
    aec.reset(seed=0)
    assert aec.agents == [f"robot_{i}" for i in range(15)]


def test_layout_option_replays_the_world() -> None:
    env = mrpp_env.parallel_env()
    obs_a, _ = env.reset(seed=1)
    layout = env.layout
    obs_b, _ = mrpp_env.parallel_env().reset(seed=99, options={"layout": layout})
    _assert_same(obs_a, obs_b)
    other, _ = mrpp_env.parallel_env().reset(seed=2)
    assert not np.array_equal(other["robot_0"]["lidar"], obs_a["robot_0"]["lidar"])


def test_communication_graph_matches_observations() -> None:
    env = mrpp_env.parallel_env(placement="grid")
    obs, _ = env.reset(seed=4)
    for _ in range(3):
        graph = env.communication_graph()
        from_obs = mrpp_env.graph_from_observations(obs, env.possible_agents)
        assert graph.agents == from_obs.agents
        np.testing.assert_array_equal(graph.edge_index, from_obs.edge_index)
        np.testing.assert_allclose(graph.edge_attr, from_obs.edge_attr, atol=1e-5)
        assert graph.num_edges > 0
        obs, *_ = env.step({a: 8 for a in env.agents})
    # both directions present, bearings opposite
    src, dst = graph.edge_index
    pairs = set(zip(src.tolist(), dst.tolist()))
    assert all((j, i) in pairs for i, j in pairs)


def _layout(starts, goals, obstacles=None) -> WorldLayout:
    return WorldLayout(
        obstacles=np.zeros((0, 5)) if obstacles is None else np.asarray(obstacles),
        starts=np.asarray(starts, dtype=float),
        goals=np.asarray(goals, dtype=float),
    )


def test_unobstructed_move_is_exact_and_goal_parks_robot() -> None:
    env = mrpp_env.parallel_env(n_robots=2, n_obstacles=0, max_cycles=20)
    env.reset(options={"layout": _layout([[5, 5], [15, 15]], [[6.2, 5], [15, 10]])})
    _, rewards, term, trunc, infos = env.step({"robot_0": 0, "robot_1": 2})
    np.testing.assert_allclose(env.positions, [[5.5, 5], [15, 15.5]], atol=1e-9)
    assert infos["robot_0"]["path_length"] == pytest.approx(0.5)
    assert not term["robot_0"] and rewards["robot_0"] == pytest.approx(0.5 - 0.01)
    _, rewards, term, _, infos = env.step({"robot_0": 0, "robot_1": 6})
    assert term["robot_0"] and infos["robot_0"]["reached"]
    assert rewards["robot_0"] == pytest.approx(0.5 + 10 - 0.01)
    assert env.agents == ["robot_1"]
    parked = env.positions[0].copy()
    # robot_1 drives into the parked robot: it cannot push it
    env.reset(options={"layout": _layout([[5, 5], [7.0, 5]], [[5.6, 5], [2, 5]])})
    env.step({"robot_0": 0, "robot_1": 8})
    parked = env.positions[0].copy()
    for _ in range(4):
        _, _, _, _, infos = env.step({"robot_1": 4})
    np.testing.assert_allclose(env.positions[0], parked)
    assert infos["robot_1"]["collided"]
    assert np.hypot(*(env.positions[1] - parked)) >= 0.4 - 0.01


# ------------------------------------------------------------------ bad input
@pytest.fixture
def live_env():
    env = mrpp_env.parallel_env(n_robots=3, n_obstacles=5)
    env.reset(seed=0)
    return env


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (9, "out of range"),
        (-1, "out of range"),
        (2.0, "not an integer"),
        (float("nan"), "NaN"),
        (True, "not an integer"),
        ("3", "not an integer"),
        (np.array([1, 2]), "not an integer"),
    ],
)
def test_bad_action_value(live_env, value, message) -> None:
    actions = {a: 8 for a in live_env.agents}
    actions["robot_1"] = value
    with pytest.raises(ValueError, match=message) as info:
        live_env.step(actions)
    assert "robot_1" in str(info.value)


def test_numpy_integer_actions_are_accepted(live_env) -> None:
    live_env.step({a: np.int64(8) for a in live_env.agents})
    live_env.step({a: np.array(8) for a in live_env.agents})


def test_missing_unknown_and_finished_agents(live_env) -> None:
    with pytest.raises(ValueError, match="missing action for live agent 'robot_2'"):
        live_env.step({"robot_0": 8, "robot_1": 8})
    with pytest.raises(ValueError, match="unknown agent 'robot_7'"):
        live_env.step({"robot_0": 8, "robot_1": 8, "robot_2": 8, "robot_7": 1})
    with pytest.raises(ValueError, match="unknown agent 'robot_7'"):
        live_env.step({"robot_7": 1})


def _one_parked_env():
    env = mrpp_env.parallel_env(n_robots=2, n_obstacles=0)
    env.reset(options={"layout": _layout([[5, 5], [15, 15]], [[5.6, 5], [15, 10]])})
    env.step({"robot_0": 0, "robot_1": 8})
    assert env.agents == ["robot_1"]
    return env


def test_actions_for_finished_agents_are_ignored_with_one_warning() -> None:
    """torchrl's masked mode and SuperSuit send actions for finished agents: ignored,
    whatever the value (as MRPPTeamEnv does), with one warning per env."""
    env = _one_parked_env()
    parked = env.positions[0].copy()
    with pytest.warns(UserWarning, match=r"finished on an earlier step \['robot_0'\]"):
        env.step({"robot_0": 1, "robot_1": 2})
    np.testing.assert_array_equal(env.positions[0], parked)
    np.testing.assert_allclose(env.positions[1], [15, 15.5], atol=1e-9)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no second warning from the same env
        for value in (3, 99, -1, 2.5, None):  # any value: the agent is gone
            env.step({"robot_0": value, "robot_1": 8})
    np.testing.assert_array_equal(env.positions[0], parked)
    # The live agent's action is still checked, unknown agents still refused.
    with pytest.raises(ValueError, match="robot_1.*out of range"):
        env.step({"robot_0": 1, "robot_1": 9})
    with pytest.raises(ValueError, match="missing action for live agent 'robot_1'"):
        env.step({"robot_0": 1})
    with pytest.raises(ValueError, match="unknown agent 'robot_2'"):
        env.step({"robot_1": 8, "robot_2": 0})
    # A fresh env warns again (once per env).
    with pytest.warns(UserWarning, match="finished on an earlier step"):
        _one_parked_env().step({"robot_0": 0, "robot_1": 8})


def test_bad_config_and_options() -> None:
    with pytest.raises(ValueError, match=r"EnvConfig.n_robots .* got 0"):
        mrpp_env.parallel_env(n_robots=0)
    with pytest.raises(ValueError, match=r"EnvConfig.map_type .* got 'maze'"):
        EnvConfig(map_type="maze")
    with pytest.raises(ValueError, match=r"EnvConfig.l_step .* got nan"):
        EnvConfig(l_step=float("nan"))
    with pytest.raises(ValueError, match="no field"):
        mrpp_env.parallel_env(n_robot=3)
    with pytest.raises(ValueError, match="render_mode"):
        mrpp_env.parallel_env(render_mode="ascii")
    env = mrpp_env.parallel_env()
    with pytest.warns(UserWarning, match="unknown key"):
        env.reset(options={"map": 1})
    with pytest.raises(ValueError, match="n_robots"):
        env.reset(options={"layout": _layout([[5, 5]], [[6, 6]])})
    with pytest.raises(RuntimeError, match="reset"):
        mrpp_env.parallel_env().step({})


@pytest.mark.parametrize(
    ("options", "shown"),
    [
        ([("layout", None)], r"list \[\('layout', None\)\]"),
        ("layout", r"str 'layout'"),
        (3, r"int 3"),
        ([], r"list \[\]"),  # falsy, once silently taken for "no options"
    ],
)
def test_reset_options_must_be_a_dict(options, shown) -> None:
    message = r"reset\(options=\.\.\.\) must be a dict \(or None\), got " + shown
    for env in (
        mrpp_env.parallel_env(n_robots=2, n_obstacles=0),
        mrpp_env.env(n_robots=2, n_obstacles=0),  # the AEC form forwards options
        mrpp_env.MRPPTeamEnv(n_robots=2, n_obstacles=0),
    ):
        with pytest.raises(ValueError, match=message):
            env.reset(seed=0, options=options)
    env = mrpp_env.parallel_env(n_robots=2, n_obstacles=0)
    first, _ = env.reset(seed=0, options=None)
    again, _ = env.reset(seed=0, options=types.MappingProxyType({}))  # any Mapping
    assert first["robot_0"]["goal"].tolist() == again["robot_0"]["goal"].tolist()


def test_impossible_world_gives_clear_error() -> None:
    config = EnvConfig(n_obstacles=500, max_world_attempts=3)
    with pytest.raises(mrpp_env.WorldGenerationError, match="n_obstacles=500"):
        mrpp_env.generate_world(config, np.random.default_rng(0))


def test_grid_planner_option_drives_the_team() -> None:
    """The paper's grid planner as the expert: labels mostly agree with the exact one."""
    exact = mrpp_env.parallel_env(n_obstacles=20)
    grid = mrpp_env.parallel_env(n_obstacles=20, planner="grid")
    _, infos_exact = exact.reset(seed=3)
    _, infos_grid = grid.reset(options={"layout": exact.layout})
    agree = np.mean(
        [infos_exact[a]["expert_action"] == infos_grid[a]["expert_action"] for a in exact.agents]
    )
    assert agree >= 0.6
    for a in exact.agents:
        d_exact, d_grid = infos_exact[a]["distance_to_goal"], infos_grid[a]["distance_to_goal"]
        assert d_exact <= d_grid + 0.05 <= 1.1 * d_exact + 0.1
    metrics = mrpp_env.run_episode(grid, options={"layout": exact.layout})
    assert metrics.success_rate >= 0.8


# ------------------------------------------------------------------ seeding, np_random
# sha256 of the float64 bytes of (obstacles, starts, goals) of the worlds of
# reset(seed=3); reset(); reset(), recorded from the code before ``np_random`` existed.
WORLDS_OF_SEED_3 = {
    (): "29708c35cf2027d17b555e0a65b84a5cd933f100098c5b250066682156ed0886",
    (("n_robots", 4), ("n_obstacles", 8)): (
        "b6ebca85b9692e16e44612c816383dc341cc0e75ef7ac90f80cb204d0ae31108"
    ),
}


@pytest.mark.parametrize("overrides", sorted(WORLDS_OF_SEED_3), ids=str)
def test_unseeded_resets_continue_the_same_world_sequence(overrides) -> None:
    env = mrpp_env.parallel_env(expert_labels=False, **dict(overrides))
    digest = hashlib.sha256()
    env.reset(seed=3)
    for k in range(3):
        if k:
            env.reset()
        for array in (env.layout.obstacles, env.layout.starts, env.layout.goals):
            digest.update(np.ascontiguousarray(array, dtype="<f8").tobytes())
    assert digest.hexdigest() == WORLDS_OF_SEED_3[overrides]


def test_np_random_is_the_seeded_generator() -> None:
    env = mrpp_env.parallel_env(n_robots=3, n_obstacles=5, expert_labels=False)
    env.reset(seed=5)
    assert isinstance(env.unwrapped.np_random, np.random.Generator)
    # reset(seed=s) gives np.random.default_rng(s) advanced by the world draw ...
    replay = np.random.default_rng(5)
    mrpp_env.generate_world(env.config, replay)
    assert env.np_random.bit_generator.state == replay.bit_generator.state
    # ... and the next unseeded world is drawn from it, so a wrapper's draws count.
    env.np_random.integers(10)
    replay.integers(10)
    env.reset()
    assert env.layout == mrpp_env.generate_world(env.config, replay)
    # Before any reset it exists (fresh entropy), and it can be replaced.
    fresh = mrpp_env.parallel_env(n_robots=3, n_obstacles=5)
    assert isinstance(fresh.np_random, np.random.Generator)
    fresh.np_random = np.random.default_rng(5)
    fresh.reset()
    other = mrpp_env.parallel_env(n_robots=3, n_obstacles=5)
    other.reset(seed=5)
    assert fresh.layout == other.layout
    with pytest.raises(ValueError, match="np_random"):
        fresh.np_random = 5


@pytest.mark.parametrize(
    "read",
    [
        lambda e: e.positions,
        lambda e: e.goals,
        lambda e: e.reached,
        lambda e: e.distance_field,
        lambda e: e.state(),
        lambda e: e.communication_graph(),
        lambda e: e.render_scene(),
    ],
    ids=["positions", "goals", "reached", "distance_field", "state", "graph", "scene"],
)
def test_state_before_reset_is_a_clear_runtime_error(read) -> None:
    env = mrpp_env.parallel_env(n_robots=3, n_obstacles=5)
    with pytest.raises(RuntimeError, match=r"call env.reset\(\) first"):
        read(env)
    assert env.num_steps == 0


# ------------------------------------------------------------------ AEC form
def test_aec_rejects_a_bad_action_at_the_turn_of_the_agent_that_acted() -> None:
    aec = mrpp_env.env(n_robots=5, n_obstacles=5, expert_labels=False)
    aec.reset(seed=0)
    assert aec.agent_selection == "robot_0"
    aec.step(8)
    aec.step(8)
    assert aec.agent_selection == "robot_2"
    for bad, message in ((9, "out of range"), (None, "not an integer"), (1.0, "not an integer")):
        with pytest.raises(ValueError, match=f"robot_2.*{message}"):
            aec.step(bad)
        assert aec.agent_selection == "robot_2"  # nothing changed: robot_2 may retry
    aec.step(8)
    aec.step(8)
    aec.step(8)  # robot_4 completes the cycle: the env steps, no stale error
    assert aec.unwrapped.num_steps == 1
    for _ in range(5):
        aec.step(8)
    assert aec.unwrapped.num_steps == 2


def test_aec_dead_agent_accepts_only_none() -> None:
    aec = mrpp_env.env(n_robots=2, n_obstacles=0)
    layout = _layout([[5, 5], [15, 15]], [[5.6, 5], [15, 10]])
    aec.reset(options={"layout": layout})
    aec.step(0)  # robot_0 reaches its goal at the end of this cycle
    aec.step(8)
    assert aec.terminations["robot_0"] and aec.agent_selection == "robot_0"
    with pytest.raises(ValueError, match="robot_0.*finished.*None"):
        aec.step(3)
    aec.step(None)
    assert aec.agent_selection == "robot_1"
    aec.step(8)


def test_revisit_penalty_charges_moving_back_onto_a_recent_position() -> None:
    from mrpp_env import RewardConfig

    def rewards_of(moves, reward):
        env = mrpp_env.parallel_env(n_robots=2, n_obstacles=0, max_cycles=20, reward=reward)
        env.reset(options={"layout": _layout([[5, 5], [15, 15]], [[12, 5], [15, 10]])})
        return [env.step({"robot_0": m, "robot_1": 8})[1]["robot_0"] for m in moves]

    moves = [0, 4, 8, 0, 0, 0]  # east, back west, wait, east (back on t1's spot), east, east
    plain = rewards_of(moves, RewardConfig())
    charged = rewards_of(moves, RewardConfig(revisit=0.5))
    extra = np.round(np.subtract(plain, charged), 9)
    assert extra.tolist() == [0.0, 0.5, 0.0, 0.5, 0.0, 0.0]
    # a window of 2 only looks two steps back: the return at step 4 (to step 1's spot,
    # three steps earlier) is not a revisit then
    short = rewards_of(moves, RewardConfig(revisit=0.5, revisit_window=2))
    assert np.round(np.subtract(plain, short), 9).tolist() == [0.0, 0.5, 0.0, 0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="RewardConfig.revisit_window"):
        RewardConfig(revisit_window=1)
