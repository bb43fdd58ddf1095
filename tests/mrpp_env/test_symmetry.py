"""The D4 symmetries of the square (:mod:`mrpp_env.datasets.symmetry`): group laws, the
tables against the geometry, and, on generated worlds, that transforming a stored team
state gives the state of the transformed world (observations, graph, expert labels and
costs).

Measured exactness (40 worlds of complex-grid, simple-grid, walls-grid and walls-random
× 8 elements, 4800 robot observations; these tests run 3 of those kinds of world): the
snapshot transform equals the transformed world bit for bit on every observation key,
lidar, visibility, costs and labels (0 mismatches; 0 robots excluded as ties: the
runner-up was always more than 1e-6 m behind); bearings agree within 2.4e-7 rad (1
float32 ulp). The pure array transform of the observations differs only by one-cell
shifts of points on a cell border: on grid placement ~70 % of the teammate cells of
channel 1 (lattice offsets are whole multiples of the 0.25 m cell; the identity and
``flip_diag`` negate no axis and move none) and 0.04-0.24 % of the obstacle cells of
channel 0 (hits on the axis rays, whose ``sin``/``cos`` is 0 or ±1e-16); the goal
channel, lidar, goal and neighbour arrays are exact.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from mrpp_env.datasets import dataset_config
from mrpp_env.datasets.reader import Snapshot
from mrpp_env.datasets.sources import snapshot_builder, team_record
from mrpp_env.datasets.symmetry import (
    ELEMENTS,
    by_name,
    transform_graph,
    transform_layout,
    transform_observation,
    transform_snapshot,
)
from mrpp_env.geometry import ACTION_DIRECTIONS
from mrpp_env.lidar import ray_directions
from mrpp_env.observation import OBSERVATION_KEYS
from mrpp_env.planner import build_distance_field, expert_decisions
from mrpp_env.world import generate_world_with_field

TIE_MARGIN = 1e-6
"""Metres: a robot whose best move beats the runner-up by no more is a tie (excluded)."""

# ------------------------------------------------------------------ group laws


def test_composition_closes_with_identity_and_inverses() -> None:
    identity = by_name("identity")
    table = [[g.compose(h).index for h in ELEMENTS] for g in ELEMENTS]
    for row in table:  # a Latin square: every product is an element, each once per row
        assert sorted(row) == list(range(8))
    for g, h, k in itertools.product(ELEMENTS, repeat=3):
        assert g.compose(h).compose(k) == g.compose(h.compose(k))
    for g in ELEMENTS:
        assert g.compose(identity) == g == identity.compose(g)
        assert g.inverse.compose(g) == identity == g.compose(g.inverse)
    assert sum(g.compose(g) == identity for g in ELEMENTS) == 6  # e, rot180, 4 mirrors


def test_matrices_are_a_faithful_orthogonal_representation() -> None:
    mats = [g.matrix for g in ELEMENTS]
    assert len({m.tobytes() for m in mats}) == 8
    for g, h in itertools.product(ELEMENTS, repeat=2):
        np.testing.assert_array_equal(g.compose(h).matrix, g.matrix @ h.matrix)
    for g in ELEMENTS:
        np.testing.assert_array_equal(g.matrix @ g.matrix.T, np.eye(2))
        assert round(np.linalg.det(g.matrix)) == g.det
        for theta in np.linspace(-3, 3, 7):  # angle map = matrix on directions
            u = np.array([math.cos(theta), math.sin(theta)])
            a = g.angles(theta)
            np.testing.assert_allclose(g.matrix @ u, [math.cos(a), math.sin(a)], atol=1e-12)
    np.testing.assert_array_equal(by_name("rot90").vectors(np.array([1.0, 2.0])), [-2.0, 1.0])
    np.testing.assert_array_equal(by_name("flip_diag").vectors(np.array([1.0, 2.0])), [2.0, 1.0])


def test_action_and_ray_permutations_are_homomorphisms_matching_the_geometry() -> None:
    rays = 360
    cos_t, sin_t = ray_directions(rays)
    ray_dirs = np.stack([cos_t, sin_t], axis=1)
    for g in ELEMENTS:
        perm = g.action_permutation
        assert sorted(perm) == list(range(9)) and perm[8] == 8
        np.testing.assert_allclose(
            ACTION_DIRECTIONS[perm], ACTION_DIRECTIONS @ g.matrix.T, atol=1e-12
        )
        rp = g.ray_permutation(rays)
        np.testing.assert_allclose(ray_dirs[rp], ray_dirs @ g.matrix.T, atol=1e-12)
        for h in ELEMENTS:
            gh = g.compose(h)
            np.testing.assert_array_equal(gh.action_permutation, perm[h.action_permutation])
            np.testing.assert_array_equal(gh.ray_permutation(rays), rp[h.ray_permutation(rays)])
            x = np.random.default_rng(0).random((2, 3, 6, 6))
            np.testing.assert_array_equal(gh.local_map(x), g.local_map(h.local_map(x)))
    np.testing.assert_array_equal(
        by_name("rot90").labels(np.array([0, 3, 7, 8, -1])), [2, 5, 1, 8, -1]
    )
    np.testing.assert_array_equal(by_name("flip_x").labels(np.array([1, 2, 4, 8])), [7, 6, 4, 8])


@pytest.mark.parametrize("rays", [0, 90, 361, 2.0])
def test_a_lidar_that_the_square_cannot_permute_is_refused(rays) -> None:
    with pytest.raises(ValueError, match=f"lidar_rays={rays}|lidar_rays must be an integer"):
        by_name("rot90").ray_permutation(rays)


def test_local_map_moves_a_cell_to_the_cell_of_the_mapped_centre() -> None:
    d, r_fov = 6, 3.0
    cell = 2 * r_fov / d
    for g in ELEMENTS:
        for row, col in itertools.product(range(d), repeat=2):
            m = np.zeros((3, d, d), dtype=np.float32)
            m[1, row, col] = 1.0
            centre = np.array([(col + 0.5) * cell - r_fov, (row + 0.5) * cell - r_fov])
            x, y = g.matrix @ centre
            out = g.local_map(m)
            assert out[1, int((y + r_fov) // cell), int((x + r_fov) // cell)] == 1.0
            assert out.sum() == 1.0 and out.dtype == np.float32


def test_edge_bearings_stay_in_the_half_open_interval() -> None:
    theta = np.array([math.pi, -math.pi / 2, 0.0, 3.0, -3.0], dtype=np.float32)
    for g in ELEMENTS:
        out = g.edge_angles(theta).astype(np.float64)
        assert out.dtype == np.float64 and np.all(out > -math.pi) and np.all(out <= math.pi + 1e-6)
        want = g.angles(theta.astype(np.float64))
        assert np.abs(np.angle(np.exp(1j * (out - want)))).max() < 1e-6


# ------------------------------------------------------------------ generated worlds


def _snapshot(config, layout, active, field=None) -> Snapshot:
    """The stored team state of ``layout`` with the robots at their starts (as the
    data set generator senses and labels it)."""
    if field is None:
        field = build_distance_field(config, layout.obstacles, layout.goals)
    n = config.n_robots
    labels, distance, costs = expert_decisions(
        field, layout.starts, np.arange(n), layout.obstacles, config
    )
    record = team_record(config, snapshot_builder(config, layout.obstacles), layout.starts,
                         layout.starts, layout.goals, active, labels, distance, costs, 0)  # fmt: skip
    record.pop("step")
    return Snapshot(config=config, world=0, obstacles=layout.obstacles, step=0, **record)


def _decided(snapshot: Snapshot) -> np.ndarray:
    """(N,) bool live robots whose best move beats the runner-up by > TIE_MARGIN."""
    moves = np.sort(np.asarray(snapshot.costs, dtype=np.float64)[:, :8], axis=1)
    return snapshot.active & (moves[:, 1] - moves[:, 0] > TIE_MARGIN)


def _shifted_by_one_cell(got: np.ndarray, want: np.ndarray) -> bool:
    """Every cell marked in one map but not the other has a marked 8-neighbour in the
    other: the point landed in a neighbouring cell."""

    def dilate(m):
        p = np.pad(m, 1)
        return np.max(
            [p[i : i + m.shape[0], j : j + m.shape[1]] for i in range(3) for j in range(3)], axis=0
        )

    return bool(np.all(dilate(want)[(got > 0) & (want == 0)] > 0)
                and np.all(dilate(got)[(want > 0) & (got == 0)] > 0))  # fmt: skip


WORLDS = [("complex-grid", 0), ("simple-grid", 1), ("walls-grid", 2)]


@pytest.fixture(scope="module", params=WORLDS, ids=[w for w, _ in WORLDS])
def world(request):
    """(config, snapshot, {element index: snapshot of the transformed world})."""
    name, seed = request.param
    config = dataset_config(name)
    layout, field = generate_world_with_field(config, np.random.default_rng(seed))
    active = np.ones(config.n_robots, dtype=bool)
    if seed == 1:
        active[[0, 5]] = False  # parked robots: still lidar obstacles, no observation
    snapshot = _snapshot(config, layout, active, field)
    images = {
        g.index: _snapshot(config, transform_layout(layout, g, config.arena_size), active)
        for g in ELEMENTS
    }
    return config, snapshot, images


def test_a_transformed_snapshot_is_the_snapshot_of_the_transformed_world(world) -> None:
    config, snapshot, images = world
    for g in ELEMENTS:
        want, got = images[g.index], transform_snapshot(snapshot, g)
        for key in ("starts", "positions", "goals", "obstacles"):
            np.testing.assert_allclose(getattr(got, key), getattr(want, key), atol=1e-12)
        np.testing.assert_array_equal(got.lidar, want.lidar, err_msg=g.name)
        np.testing.assert_array_equal(got.visible, want.visible, err_msg=g.name)
        np.testing.assert_array_equal(got.costs, want.costs, err_msg=g.name)
        obs, obs_want = got.observations(), want.observations()
        for key in OBSERVATION_KEYS:  # bit-exact: the env's own rasteriser on both
            np.testing.assert_array_equal(
                getattr(obs, key), getattr(obs_want, key), err_msg=f"{g.name} {key}"
            )
        graph, graph_want = got.graph(), want.graph()
        np.testing.assert_array_equal(graph.edge_index, graph_want.edge_index)
        mapped = transform_graph(snapshot.graph(), g)
        np.testing.assert_array_equal(mapped.edge_index, graph_want.edge_index)
        np.testing.assert_allclose(mapped.edge_attr[:, 0], graph_want.edge_attr[:, 0], rtol=1e-6)
        gap = mapped.edge_attr[:, 1].astype(np.float64) - graph_want.edge_attr[:, 1]
        assert np.abs(np.angle(np.exp(1j * gap))).max(initial=0.0) < 1e-6, g.name


def test_expert_labels_of_the_transformed_world_are_the_permuted_labels(world) -> None:
    config, snapshot, images = world
    decided = _decided(snapshot)
    assert decided.sum() >= config.n_robots - 3  # ties are rare: ~never measured
    for g in ELEMENTS:
        want = images[g.index]
        np.testing.assert_array_equal(
            g.labels(snapshot.labels)[decided], want.labels[decided], err_msg=g.name
        )
        np.testing.assert_array_equal(want.labels[~snapshot.active], -1)
        # the check tells the elements apart: any other element's labels disagree
        for h in ELEMENTS:
            if h != g:
                assert np.any(h.labels(snapshot.labels)[decided] != want.labels[decided]), (
                    g.name,
                    h.name,
                )


def test_observation_arrays_transform_exactly_up_to_points_on_cell_borders(world) -> None:
    config, snapshot, images = world
    obs = snapshot.observations()
    marked = shifted = 0
    for g in ELEMENTS:
        got, want = transform_observation(obs, g), images[g.index].observations()
        for key in ("lidar", "goal", "neighbor_mask", "neighbor_offset"):
            np.testing.assert_array_equal(
                getattr(got, key), getattr(want, key), err_msg=f"{g.name} {key}"
            )
        np.testing.assert_array_equal(got.local_map[:, 2], want.local_map[:, 2], err_msg=g.name)
        for k in range(len(obs.robot_ids)):
            for channel in (0, 1):
                a, b = got.local_map[k, channel], want.local_map[k, channel]
                assert _shifted_by_one_cell(a, b), (g.name, k, channel)
        marked += int((want.local_map[:, 0] > 0).sum())
        shifted += int((got.local_map[:, 0] != want.local_map[:, 0]).sum())
    assert shifted <= 0.02 * marked  # hits on the axis rays (0.04-0.24 % measured)
    one = {key: getattr(obs, key)[0] for key in OBSERVATION_KEYS}  # one robot's dict
    g = by_name("rot90")
    np.testing.assert_array_equal(
        transform_observation(one, g)["local_map"], g.local_map(obs.local_map[0])
    )
    with pytest.raises(ValueError, match="unknown observation key"):
        transform_observation({"map": obs.local_map}, g)
