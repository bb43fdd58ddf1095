"""Property tests over random worlds: physics tolerances, lidar, expert distances, success."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import mrpp_env
from mrpp_env.geometry import clearance_to_static, obstacle_segments, wall_segments
from mrpp_env.lidar import lidar_scan, lidar_scan_reference

PENETRATION_TOL = 0.01  # metres, the physics contract

worlds = st.fixed_dictionaries(
    {
        "seed": st.integers(0, 2**31 - 1),
        "map_type": st.sampled_from(["simple", "complex"]),
        "placement": st.sampled_from(["random", "grid"]),
        "n_obstacles": st.integers(20, 40),
    }
)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(world=worlds, policy=st.sampled_from(["random", "expert"]))
def test_rollouts_respect_physics_and_sensing(world, policy) -> None:
    seed = world.pop("seed")
    env = mrpp_env.parallel_env(max_cycles=40, **world)
    cfg = env.config
    r = cfg.robot_radius
    obs, infos = env.reset(seed=seed)
    obstacles = env.layout.obstacles
    segments = np.concatenate([obstacle_segments(obstacles), wall_segments(cfg.arena_size)])
    rng = np.random.default_rng(seed)
    step = 0
    while True:
        pos = env.positions
        # no penetration of obstacles, walls or teammates beyond 1 cm; inside the arena
        assert clearance_to_static(pos, obstacles, cfg.arena_size).min() >= r - PENETRATION_TOL
        gaps = np.hypot(*(pos[:, None] - pos[None]).transpose(2, 0, 1)) + np.eye(len(pos)) * 99
        assert gaps.min() >= 2 * r - PENETRATION_TOL
        assert np.all((pos >= r - PENETRATION_TOL) & (pos <= cfg.arena_size - r + PENETRATION_TOL))
        # lidar within range and equal to the numpy reference
        ids = np.array([env.possible_agents.index(a) for a in obs])
        if step % 5 == 0 and len(ids):
            fast = lidar_scan(ids, pos, r, segments, cfg.lidar_rays, cfg.lidar_range)
            ref = lidar_scan_reference(ids, pos, r, segments, cfg.lidar_rays, cfg.lidar_range)
            np.testing.assert_allclose(fast, ref, atol=1e-6, rtol=0)
            np.testing.assert_allclose(
                np.stack([obs[a]["lidar"] for a in obs]), fast.astype(np.float32)
            )
        for agent, o in obs.items():
            assert o["lidar"].max() <= cfg.lidar_range
            i = env.possible_agents.index(agent)
            straight = np.hypot(*(pos[i] - env.goals[i]))
            assert infos[agent]["distance_to_goal"] >= straight - 1e-9
        if not env.agents:
            break
        if policy == "expert":
            actions = {a: infos[a]["expert_action"] for a in env.agents}
        else:
            actions = {a: int(rng.integers(9)) for a in env.agents}
        obs, _, _, _, infos = env.step(actions)
        step += 1


def test_expert_driven_team_reaches_95_percent_of_goals() -> None:
    reached = total = 0
    for seed in range(8):
        for map_type in ("simple", "complex"):
            placement = "grid" if seed % 2 else "random"
            env = mrpp_env.parallel_env(map_type=map_type, placement=placement, n_obstacles=40)
            metrics = mrpp_env.run_episode(env, seed=1000 + seed)
            reached += round(metrics.success_rate * metrics.n_robots)
            total += metrics.n_robots
    assert reached / total >= 0.95, reached / total


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), shift=st.tuples(st.floats(-3, 3), st.floats(-3, 3)))
def test_observations_are_translation_invariant(seed, shift) -> None:
    """Shifting every obstacle, start and goal (walls far away) changes no observation."""
    rng = np.random.default_rng(seed)
    n = 4
    obstacles = np.column_stack(
        [
            rng.uniform(44, 56, (6, 2)),
            rng.choice([1.0, 2.0, 3.0], 6),
            np.full(6, 0.5),
            rng.uniform(0, np.pi, 6),
        ]
    )
    starts = np.array([[48.0, 48.0], [51.0, 49.0], [49.5, 52.0], [52.0, 52.5]])
    goals = starts[::-1] + 0.3
    cfg = mrpp_env.EnvConfig(arena_size=100.0, n_robots=n, n_obstacles=6)
    moved = np.array([*shift, 0.0, 0.0, 0.0])
    base = mrpp_env.WorldLayout(obstacles, starts, goals)
    other = mrpp_env.WorldLayout(obstacles + moved, starts + shift, goals + shift)
    # Random obstacles may overlap the fixed starts: sensing is tested on any state.
    a, _ = mrpp_env.parallel_env(cfg).reset(options={"layout": base, "validate_layout": False})
    b, _ = mrpp_env.parallel_env(cfg).reset(options={"layout": other, "validate_layout": False})
    for agent in a:
        np.testing.assert_allclose(a[agent]["lidar"], b[agent]["lidar"], atol=1e-4)
        np.testing.assert_allclose(a[agent]["goal"], b[agent]["goal"], atol=1e-4)
        np.testing.assert_allclose(
            a[agent]["neighbor_offset"], b[agent]["neighbor_offset"], atol=1e-4
        )
        np.testing.assert_array_equal(a[agent]["neighbor_mask"], b[agent]["neighbor_mask"])
        # map cells may flip only where a hit lies within float rounding of a cell border
        assert np.abs(a[agent]["local_map"] - b[agent]["local_map"]).sum() <= 4
