"""Torch data loading (mrpp_agents.data.loading): exactness against the env, flat collation,
worker determinism, device moves."""

import pickle
import warnings

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import mrpp_env  # noqa: E402
from mrpp_agents.data.batching import TeamBatch, TeamSample, collate_teams  # noqa: E402
from mrpp_agents.data.loading import ShardBlockSampler, TeamSnapshotDataset, make_loader  # noqa: E402
from mrpp_env.datasets import DatasetReader, generate_dataset  # noqa: E402

SMALL = mrpp_env.EnvConfig(n_robots=5, n_obstacles=10)


@pytest.fixture(scope="module")
def grid_root(tmp_path_factory):
    """complex-grid, 15 robots, 40 snapshots: train 24 in 3 shards of 8."""
    root = tmp_path_factory.mktemp("complex-grid")
    generate_dataset("complex-grid", 40, root, snapshots_per_shard=8, progress=False)
    return root


@pytest.fixture(scope="module")
def sparse_root(tmp_path_factory):
    """Rollout snapshots of 5 robots with a short r_com: varying K, isolated robots."""
    root = tmp_path_factory.mktemp("sparse")
    generate_dataset(
        "simple-random",
        40,
        root,
        source="rollout",
        snapshots_per_shard=8,
        base_config=SMALL.replace(r_com=2.5),
        progress=False,
    )
    return root


def test_sample_matches_env_observation(grid_root):
    reader = DatasetReader(grid_root)
    dataset = TeamSnapshotDataset(grid_root, "train")
    assert dataset.config == reader.config
    assert len(dataset) == reader.split_size("train") == 24
    env = mrpp_env.parallel_env(config=reader.config)
    for i in (0, 9, len(dataset) - 1):
        snap = reader.snapshot("train", i)
        sample = dataset[i]
        assert isinstance(sample, TeamSample)
        layout = mrpp_env.WorldLayout(snap.obstacles, snap.positions, snap.goals)
        obs, infos = env.reset(options={"layout": layout})
        agents = env.possible_agents
        assert sample.robot_ids.tolist() == list(range(len(agents)))  # all live at starts
        for row, agent in enumerate(agents):
            for key in ("local_map", "lidar", "goal", "neighbor_mask", "neighbor_offset"):
                got = getattr(sample, key)[row].numpy()
                assert got.dtype == obs[agent][key].dtype, key
                np.testing.assert_array_equal(got, obs[agent][key], err_msg=key)
            assert int(sample.labels[row]) == infos[agent]["expert_action"]
            assert int(sample.labels[row]) == int(snap.labels[row])
        graph = env.communication_graph()
        np.testing.assert_array_equal(sample.edge_index.numpy(), graph.edge_index)
        np.testing.assert_array_equal(sample.edge_attr.numpy(), graph.edge_attr)
        assert sample.world == snap.world and sample.index == i
        assert sample.labels.dtype == torch.int64 and sample.edge_index.dtype == torch.int64
        d = reader.config.local_map_size
        assert sample.local_map.shape == (len(agents), 3, d, d)
        assert sample.local_map.dtype == torch.float32


def test_dataset_negative_index_and_bounds(grid_root):
    dataset = TeamSnapshotDataset(grid_root, "val")
    assert dataset[-1].index == len(dataset) - 1
    with pytest.raises(IndexError):
        dataset[len(dataset)]


def test_dataset_pickles_without_arrays_and_lru(grid_root):
    dataset = TeamSnapshotDataset(grid_root, "train", cache_shards=2)
    for i in range(len(dataset)):  # visits 3 shards
        dataset[i]
    assert len(dataset._cache) == 2
    clone = pickle.loads(pickle.dumps(dataset))
    assert len(clone._cache) == 0
    assert len(pickle.dumps(dataset)) < 50_000
    torch.testing.assert_close(clone[5].local_map, dataset[5].local_map, rtol=0, atol=0)


def _check_batch(batch: TeamBatch, samples: list[TeamSample]) -> None:
    nodes = [s.num_nodes for s in samples]
    edges = [s.num_edges for s in samples]
    assert batch.num_teams == len(samples)
    assert batch.num_nodes == sum(nodes) and batch.num_edges == sum(edges)
    assert batch.ptr.tolist() == np.concatenate([[0], np.cumsum(nodes)]).tolist()
    assert batch.edge_ptr.tolist() == np.concatenate([[0], np.cumsum(edges)]).tolist()
    assert batch.batch.tolist() == [b for b, k in enumerate(nodes) for _ in range(k)]
    assert batch.batch.dtype == torch.int64 and batch.edge_index.dtype == torch.int64
    for b, s in enumerate(samples):
        lo, hi = int(batch.ptr[b]), int(batch.ptr[b + 1])
        elo, ehi = int(batch.edge_ptr[b]), int(batch.edge_ptr[b + 1])
        assert torch.equal(batch.labels[lo:hi], s.labels)
        assert torch.equal(batch.local_map[lo:hi], s.local_map)
        assert torch.equal(batch.goal[lo:hi], s.goal)
        assert torch.equal(batch.robot_ids[lo:hi], s.robot_ids)
        assert torch.equal(batch.edge_index[:, elo:ehi] - lo, s.edge_index)
        assert torch.equal(batch.edge_attr[elo:ehi], s.edge_attr)
    if batch.num_edges:  # edges never cross teams
        team = batch.batch[batch.edge_index]
        assert torch.equal(team[0], team[1])
        assert int(batch.edge_index.min()) >= 0 and int(batch.edge_index.max()) < batch.num_nodes


def test_collate_flat_layout(grid_root):
    dataset = TeamSnapshotDataset(grid_root, "train")
    samples = [dataset[i] for i in (3, 0, 17, 8)]
    _check_batch(collate_teams(samples), samples)


def test_collate_varying_teams_and_isolated_robots(sparse_root):
    dataset = TeamSnapshotDataset(sparse_root, "train")
    samples = [dataset[i] for i in range(len(dataset))]
    sizes = {s.num_nodes for s in samples}
    assert len(sizes) > 1, "rollout data set should have teams of several sizes"
    degree = [
        torch.bincount(s.edge_index[1], minlength=s.num_nodes) if s.num_edges else None
        for s in samples
    ]
    assert any(d is None or bool((d == 0).any()) for d in degree), "no isolated robot"
    for s in samples:  # rollout labels of live robots are real actions
        assert int(s.labels.min()) >= 0 and int(s.labels.max()) < dataset.config.n_actions
    _check_batch(collate_teams(samples), samples)
    no_edges = [s for s in samples if s.num_edges == 0]
    if no_edges:
        _check_batch(collate_teams(no_edges), no_edges)


def test_collate_synthetic_edge_free_and_empty_team():
    def team(k, e):
        src = torch.arange(e) % max(k, 1)
        return TeamSample(
            robot_ids=torch.arange(k),
            local_map=torch.rand(k, 3, 4, 4),
            lidar=torch.rand(k, 8),
            goal=torch.rand(k, 2),
            neighbor_mask=torch.zeros(k, 3),
            neighbor_offset=torch.zeros(k, 3, 2),
            labels=torch.randint(0, 9, (k,)),
            distance=torch.rand(k),
            costs=torch.rand(k, 9),
            edge_index=torch.stack([src, (src + 1) % max(k, 1)]).long().reshape(2, e),
            edge_attr=torch.rand(e, 2),
            world=0,
            step=0,
            index=0,
        )

    samples = [team(3, 0), team(0, 0), team(2, 2), team(1, 0)]
    batch = collate_teams(samples)
    _check_batch(batch, samples)
    assert batch.ptr.tolist() == [0, 3, 3, 5, 6]
    assert batch.edge_index.tolist() == [[3, 4], [4, 3]]
    isolated = collate_teams([team(3, 0), team(2, 0)])
    assert isolated.edge_index.shape == (2, 0) and isolated.edge_attr.shape == (0, 2)
    with pytest.raises(ValueError):
        collate_teams([])


def _batches(loader):
    return [(b.indices.tolist(), b.labels, b.local_map, b.edge_index, b.edge_attr) for b in loader]


def _same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x[0] == y[0]
        for u, v in zip(x[1:], y[1:]):
            assert torch.equal(u, v)


def test_loader_workers_match_and_seeded(grid_root):
    kw = {"batch_size": 5, "shuffle": True, "seed": 3, "cache_shards": 2}
    serial = make_loader(grid_root, "train", num_workers=0, **kw)
    parallel = make_loader(grid_root, "train", num_workers=2, **kw)
    first = _batches(serial)
    _same(first, _batches(parallel))
    _same(_batches(serial), _batches(parallel))  # second epoch too (persistent workers)
    order = [i for b in first for i in b[0]]
    assert sorted(order) == list(range(24)) and order != list(range(24))
    again = [i for b in _batches(make_loader(grid_root, "train", **kw)) for i in b[0]]
    assert again == order
    other = make_loader(grid_root, "train", **{**kw, "seed": 4})
    assert [i for b in _batches(other) for i in b[0]] != order


def test_sampler_blocks_keep_shards_together(grid_root):
    dataset = TeamSnapshotDataset(grid_root, "train")
    order = list(ShardBlockSampler(dataset, 1, torch.Generator().manual_seed(0)))
    shards = [dataset.locate(i)[0] for i in order]
    changes = sum(a != b for a, b in zip(shards, shards[1:]))
    assert sorted(order) == list(range(len(dataset))) and changes == dataset.num_shards - 1
    uniform = make_loader(grid_root, "train", shuffle="uniform", batch_size=24)
    assert sorted(next(iter(uniform)).indices.tolist()) == list(range(24))
    ordered = make_loader(grid_root, "test", batch_size=4)  # default: no shuffle off train
    assert [i for b in ordered for i in b.indices.tolist()] == list(range(8))


def test_batch_to_and_pin_memory(grid_root):
    batch = next(iter(make_loader(grid_root, "train", batch_size=3)))
    moved = batch.to("cpu")
    assert isinstance(moved, TeamBatch) and moved.num_teams == 3
    assert torch.equal(moved.edge_index, batch.edge_index)
    with warnings.catch_warnings():  # CPU-only torch warns and does not pin
        warnings.simplefilter("ignore")
        pinned = next(iter(make_loader(grid_root, "train", batch_size=3, pin_memory=True)))
    assert isinstance(pinned, TeamBatch) and torch.equal(pinned.labels, batch.labels)
    if not torch.cuda.is_available():
        pytest.skip("pin_memory needs an accelerator (CPU-only torch)")
    assert batch.pin_memory().is_pinned()
    assert pinned.is_pinned()
    assert pinned.to("cuda", non_blocking=True).local_map.is_cuda
