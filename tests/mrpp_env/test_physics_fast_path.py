"""The physics fast path (mrpp_env.physics, *Fast path*): sound, exact where it applies,
and equal to always stepping pymunk over whole episodes up to the contact solver's
tolerance."""

from __future__ import annotations

import numpy as np
import pytest

import mrpp_env
from mrpp_env import EnvConfig
from mrpp_env._sweep import team_move_clear
from mrpp_env.geometry import rectangle_corners
from mrpp_env.physics import GLIDE_MARGIN, PhysicsWorld

RADIUS = 0.2
ARENA = 10.0


def _boxes(corners: np.ndarray) -> np.ndarray:
    return np.concatenate([corners.min(axis=1), corners.max(axis=1)], axis=1).reshape(-1, 4)


def _sampled_clearance(starts, moves, corners, samples: int = 200) -> float:
    """Least distance (metres) between discs' surfaces and anything else over the step,
    sampled at ``samples + 1`` instants (an independent, brute-force reference)."""
    best = np.inf
    for t in np.linspace(0.0, 1.0, samples + 1):
        p = starts + t * moves
        border = np.min(np.concatenate([p, ARENA - p], axis=1)) - RADIUS
        best = min(best, border)
        if len(p) > 1:
            d = np.hypot(*(p[:, None] - p[None, :]).transpose(2, 0, 1))
            d[np.diag_indices(len(p))] = np.inf
            best = min(best, d.min() - 2 * RADIUS)
        if len(corners):
            best = min(best, _point_quads_distance(p, corners).min() - RADIUS)
    return best


def _point_quads_distance(points: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """(K,) distance from each point to the nearest convex quadrilateral (0 inside)."""
    a = corners
    b = np.roll(corners, -1, axis=1)
    out = np.full(len(points), np.inf)
    for k, q in enumerate(points):
        ab = b - a  # (M, 4, 2)
        t = np.clip(((q - a) * ab).sum(-1) / (ab * ab).sum(-1), 0.0, 1.0)
        edge = np.hypot(*(a + t[..., None] * ab - q).transpose(2, 0, 1)).min(axis=1)
        cross = ab[..., 0] * (q[1] - a[..., 1]) - ab[..., 1] * (q[0] - a[..., 0])
        inside = (cross >= 0).all(axis=1)
        out[k] = np.where(inside, 0.0, edge).min()
    return out


def test_a_clear_verdict_is_never_wrong_and_not_always_false() -> None:
    rng = np.random.default_rng(0)
    obstacles = np.array([[3.0, 3.0, 2.0, 0.5, 0.3], [7.0, 6.0, 1.5, 0.5, 1.2]])
    corners = np.ascontiguousarray(rectangle_corners(obstacles))
    clear = blocked = 0
    for _ in range(400):
        starts = rng.uniform(0.3, ARENA - 0.3, size=(4, 2))
        moves = rng.uniform(-0.6, 0.6, size=(4, 2)) * (rng.random((4, 1)) < 0.8)
        verdict = team_move_clear(
            starts, moves, RADIUS, GLIDE_MARGIN, corners, _boxes(corners), ARENA
        )
        sampled = _sampled_clearance(starts, moves, corners)
        if verdict:
            clear += 1
            assert sampled > GLIDE_MARGIN - 1e-9  # sound: never clear when anything is near
        else:
            blocked += 1
            # a refusal has a reason: something comes within the margin (sampling may
            # miss the exact closest instant by a few mm, no more)
            assert sampled <= GLIDE_MARGIN + 0.01
    assert clear > 50 and blocked > 50


@pytest.mark.parametrize(
    ("starts", "moves"),
    [
        ([[2.0, 5.0], [4.0, 5.0]], [[0.8, 0.0], [-0.8, 0.0]]),  # head-on: meet mid-step
        ([[2.0, 5.0], [2.2, 7.0]], [[0.0, 0.0], [0.0, -2.5]]),  # swept across a standing one
        ([[0.2 + GLIDE_MARGIN / 2, 5.0]], [[0.0, 0.0]]),  # resting against the border
        ([[5.0, 4.5]], [[0.0, 0.55]]),  # ends 0.05 m into the obstacle's inflation
    ],
)
def test_contacts_during_the_step_are_refused(starts, moves) -> None:
    obstacles = np.array([[5.0, 5.5, 2.0, 0.5, 0.0]])
    corners = np.ascontiguousarray(rectangle_corners(obstacles))
    starts, moves = np.array(starts, float), np.array(moves, float)
    assert not team_move_clear(starts, moves, RADIUS, GLIDE_MARGIN, corners, _boxes(corners), ARENA)
    # and the same move far from everything is clear
    far = np.array([[1.0, 1.0], [1.0, 2.0]])[: len(starts)]
    assert team_move_clear(far, moves * 0.1, RADIUS, GLIDE_MARGIN, corners, _boxes(corners), ARENA)


def _expert_episode(seed: int) -> tuple[EnvConfig, object, list[tuple[np.ndarray, np.ndarray]]]:
    """An expert-driven episode's layout and per-step (displacements, parked)."""
    cfg = EnvConfig(n_robots=8, arena_size=12.0, n_obstacles=10, max_cycles=60)
    env = mrpp_env.parallel_env(cfg)
    _, infos = env.reset(seed=seed)
    core = env.unwrapped
    layout, moves = core.layout, []
    physics_step = core._physics.step

    def spy(displacements):
        moves.append((np.array(displacements, copy=True), core._physics.parked))
        return physics_step(displacements)

    core._physics.step = spy
    rng = np.random.default_rng(seed)
    while env.agents:  # the expert, with a few random moves so that robots touch
        actions = {
            a: infos[a]["expert_action"] if rng.random() > 0.2 else int(rng.integers(9))
            for a in env.agents
        }
        *_, infos = env.step(actions)
    return cfg, layout, moves


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_path_equals_pymunk_every_step(seed: int) -> None:
    cfg, layout, moves = _expert_episode(seed)
    worlds = {
        fast: PhysicsWorld(
            layout.obstacles, cfg.arena_size, cfg.robot_radius, layout.starts, fast_path=fast
        )  # fmt: skip
        for fast in (True, False)
    }
    worst = 0.0
    for displacements, parked in moves:
        results = {}
        for fast, world in worlds.items():
            for i in np.flatnonzero(parked & ~world.parked):
                world.park(int(i))
            took_fast = world.fast_steps
            results[fast] = (*world.step(displacements), world.fast_steps > took_fast)
        (p_fast, c_fast, glided), (p_slow, c_slow, _) = results[True], results[False]
        assert np.array_equal(c_fast, c_slow)
        if glided and worst == 0.0:  # same state so far: the glide is pymunk bit for bit
            assert np.array_equal(p_fast, p_slow)
        worst = max(worst, float(np.abs(p_fast - p_slow).max()))
    assert worst < 1e-4
    fast_world = worlds[True]
    assert worlds[False].fast_steps == 0
    assert 0.2 < fast_world.fast_steps / fast_world.steps < 1.0  # both paths exercised


def test_a_glided_step_is_bitwise_pymunk_from_the_same_state() -> None:
    rng = np.random.default_rng(4)
    obstacles = np.array([[5.0, 5.0, 2.0, 0.5, 0.7]])
    for _ in range(30):
        starts = rng.uniform(0.5, ARENA - 0.5, size=(5, 2))
        moves = rng.uniform(-0.5, 0.5, size=(5, 2))
        fast = PhysicsWorld(obstacles, ARENA, RADIUS, starts)
        slow = PhysicsWorld(obstacles, ARENA, RADIUS, starts, fast_path=False)
        p_fast, c_fast = fast.step(moves)
        p_slow, c_slow = slow.step(moves)
        if fast.fast_steps:
            assert np.array_equal(p_fast, p_slow) and not c_fast.any()
        assert np.array_equal(c_fast, c_slow)


def test_env_option_turns_the_fast_path_off() -> None:
    for fast in (True, False):
        env = mrpp_env.parallel_env(EnvConfig(physics_fast_path=fast))
        _, infos = env.reset(seed=0)
        for _ in range(20):
            *_, infos = env.step({a: infos[a]["expert_action"] for a in env.agents})
        assert (env.unwrapped._physics.fast_steps > 0) == fast
