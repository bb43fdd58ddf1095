"""D4 augmentation of behaviour cloning (mrpp_agents.data.augment, ``TrainConfig.augment``):
seeded, per snapshot, labels permuted with the maps, training split only."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import mrpp_env  # noqa: E402
from mrpp_agents.bc import train as train_module  # noqa: E402
from mrpp_agents.bc.config import TrainConfig  # noqa: E402
from mrpp_agents.bc.steps import EpochLoader, epoch_batches  # noqa: E402
from mrpp_agents.bc.train import train  # noqa: E402
from mrpp_agents.data.loading import TeamSnapshotDataset, make_loader  # noqa: E402
from mrpp_env.datasets import generate_dataset  # noqa: E402
from mrpp_env.datasets.symmetry import ELEMENTS  # noqa: E402


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """complex-grid, 6 robots, 40 snapshots (train 24 in 3 shards)."""
    root = tmp_path_factory.mktemp("grid")
    generate_dataset(
        "complex-grid",
        40,
        root,
        base_config=mrpp_env.EnvConfig(n_robots=6, n_obstacles=10),
        snapshots_per_shard=8,
        progress=False,
    )
    return root


def _tensors(batch):
    return {k: v for k, v in vars(batch).items() if isinstance(v, torch.Tensor)}


def _same(a, b) -> bool:
    return all(torch.equal(x, _tensors(b)[k]) for k, x in _tensors(a).items())


def test_augmented_loader_is_deterministic_for_a_seed(data) -> None:
    dataset = TeamSnapshotDataset(data, "train")

    def batches(seed, augment="d4"):
        return list(make_loader(dataset, batch_size=4, seed=seed, augment=augment))

    first, again, other = batches(3), batches(3), batches(4)
    assert all(_same(a, b) for a, b in zip(first, again, strict=True))
    assert not all(_same(a, b) for a, b in zip(first, other, strict=True))
    # the order is that of the unaugmented loader of the same seed; only the samples differ
    plain = batches(3, "none")
    assert [b.indices.tolist() for b in first] == [b.indices.tolist() for b in plain]
    assert not all(_same(a, b) for a, b in zip(first, plain, strict=True))
    with pytest.raises(ValueError, match="augment must be one of"):
        make_loader(dataset, augment="rot")


def test_batches_are_transformed_samples_with_labels_permuted_like_the_maps(data) -> None:
    dataset = TeamSnapshotDataset(data, "train")
    pairs = list(make_loader(dataset, batch_size=4, seed=5, augment="d4").sampler)
    batches = list(make_loader(dataset, batch_size=4, seed=5, augment="d4"))
    assert len({element for _, element in pairs}) >= 5  # uniform over 8: most appear
    flat = [i for batch in batches for i in batch.indices.tolist()]
    assert flat == [i for i, _ in pairs]
    moved = 0
    for (index, element), (batch, team) in zip(
        pairs, [(b, t) for b in batches for t in range(b.num_teams)], strict=True
    ):
        g, plain = ELEMENTS[element], dataset[index]
        nodes = slice(int(batch.ptr[team]), int(batch.ptr[team + 1]))
        edges = slice(int(batch.edge_ptr[team]), int(batch.edge_ptr[team + 1]))
        labels = batch.labels[nodes].numpy()
        np.testing.assert_array_equal(labels, g.labels(plain.labels.numpy()))
        np.testing.assert_array_equal(batch.costs[nodes].numpy(), g.per_action(plain.costs.numpy()))
        # the goal channel and the goal vector move with the label's permutation
        np.testing.assert_array_equal(
            batch.local_map[nodes, 2].numpy(), g.local_map(plain.local_map[:, 2].numpy())
        )
        np.testing.assert_array_equal(batch.goal[nodes].numpy(), g.vectors(plain.goal.numpy()))
        np.testing.assert_array_equal(batch.lidar[nodes].numpy(), g.lidar(plain.lidar.numpy()))
        np.testing.assert_array_equal(
            batch.neighbor_offset[nodes].numpy(), g.vectors(plain.neighbor_offset.numpy())
        )
        np.testing.assert_array_equal(batch.neighbor_mask[nodes], plain.neighbor_mask)
        np.testing.assert_array_equal(
            batch.edge_index[:, edges] - batch.ptr[team], plain.edge_index
        )
        attr = batch.edge_attr[edges].double().numpy()
        np.testing.assert_allclose(attr[:, 0], plain.edge_attr[:, 0].numpy(), rtol=1e-6)
        want = g.angles(plain.edge_attr[:, 1].double().numpy())
        assert np.abs(np.angle(np.exp(1j * (attr[:, 1] - want)))).max(initial=0.0) < 1e-6
        moved += int(element != 0 and not np.array_equal(labels, plain.labels.numpy()))
    assert moved > 0 and math.isclose(len(pairs), len(dataset))


def test_persistent_epoch_loader_gives_the_fresh_loaders_augmented_batches(data) -> None:
    dataset = TeamSnapshotDataset(data, "train")
    cfg = TrainConfig(iterations=8, batch_size=4, seed=2, augment="d4")
    loader = EpochLoader(dataset, cfg)
    for epoch in (0, 1):  # 8 batches of 4 > 24 snapshots: a second pass within the epoch
        got, want = list(loader.epoch(epoch)), list(epoch_batches(dataset, cfg, epoch))
        assert all(_same(a, b) for a, b in zip(got, want, strict=True))
    first = [b.labels for b in epoch_batches(dataset, cfg, 0)]
    second = [b.labels for b in epoch_batches(dataset, cfg, 1)]
    assert not all(torch.equal(a, b) for a, b in zip(first, second, strict=True))


def test_training_augments_only_the_training_split(data, tmp_path, monkeypatch) -> None:
    with pytest.raises(ValueError, match=r"TrainConfig.augment must be one of \('none', 'd4'\)"):
        TrainConfig(augment="rot90")
    calls = []
    real = train_module.make_loader

    def spy(*args, **kwargs):
        calls.append((args[1], kwargs.get("augment", "none")))
        return real(*args, **kwargs)

    monkeypatch.setattr(train_module, "make_loader", spy)
    cfg = TrainConfig(epochs=1, iterations=2, batch_size=4, seed=0, augment="d4")
    one = train("graphsage", data, tmp_path / "a", hops=1, config=cfg, progress=False)
    assert sorted(calls) == [("test", "none"), ("val", "none")]
    two = train("graphsage", data, tmp_path / "b", hops=1, config=cfg, progress=False)
    assert one == two
    a = torch.load(tmp_path / "a" / "best.pt", weights_only=True)
    b = torch.load(tmp_path / "b" / "best.pt", weights_only=True)
    assert all(torch.equal(v, b[k]) for k, v in a.items())


def test_augment_is_a_train_cli_option(capsys) -> None:
    from mrpp_agents.cli import main

    assert main(["train", "--help"]) == 0
    assert "--augment {none,d4}" in capsys.readouterr().out
