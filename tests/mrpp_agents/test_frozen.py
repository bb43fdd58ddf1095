"""The frozen-encoder protocol: feature caches and heads trained on them."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import mrpp_env  # noqa: E402
from mrpp_agents.bc.config import TrainConfig  # noqa: E402
from mrpp_agents.bc.train import train  # noqa: E402
from mrpp_agents.data.loading import make_loader  # noqa: E402
from mrpp_agents.evaluation.offline import network_predictions  # noqa: E402
from mrpp_agents.frozen import (  # noqa: E402
    HeadConfig,
    build_cache,
    head_predictions,
    load_cache,
    train_head,  # noqa: E402
)
from mrpp_agents.runs.checkpoint import CheckpointError, load_network  # noqa: E402
from mrpp_agents.runs.rundir import ResumeError, RunDir  # noqa: E402
from mrpp_env.datasets import generate_dataset  # noqa: E402


@pytest.fixture(scope="module")
def stage1(tmp_path_factory):
    """A tiny data set, a CNN trained end to end on it, and its feature cache."""
    root = tmp_path_factory.mktemp("frozen")
    generate_dataset("simple-random", 40, root / "data", snapshots_per_shard=8, progress=False,
                     base_config=mrpp_env.EnvConfig(n_robots=5, n_obstacles=10))  # fmt: skip
    train("cnn", root / "data", root / "cnn", config=TrainConfig(epochs=1, iterations=3,
          batch_size=4), progress=False)  # fmt: skip
    cache = build_cache(root / "cnn", root / "data", root / "cache", progress=False)
    return root, cache


def test_cache_holds_the_encoders_features_in_split_order(stage1) -> None:
    root, cache = stage1
    record, splits = load_cache(cache)
    net = load_network(root / "cnn")
    batch = next(iter(make_loader(root / "data", "test", batch_size=64, shuffle=False)))
    test = splits["test"]
    with torch.no_grad():
        expected = net.encode(batch.local_map)
    assert torch.allclose(test.features[: len(expected)], expected, atol=1e-6)
    assert torch.equal(test.labels[: batch.num_nodes], batch.labels)
    # a team's batch rebuilds that team's graph with node-local edges shifted
    features, edge_index, edge_attr, labels, worlds = test.batch(torch.tensor([1, 0]))
    n1 = int(batch.ptr[2] - batch.ptr[1])
    own = batch.edge_index[:, batch.edge_ptr[1] : batch.edge_ptr[2]] - batch.ptr[1]
    assert torch.equal(edge_index[:, : own.shape[1]], own)
    assert torch.equal(labels[:n1], batch.labels[batch.ptr[1] : batch.ptr[2]])
    assert record["splits"]["test"]["robots"] == len(network_predictions(net, root / "data").labels)
    # an existing cache of the same encoder and data is kept, not rebuilt
    stamp = (cache / "train.npz").stat().st_mtime_ns
    build_cache(root / "cnn", root / "data", cache, progress=False)
    assert (cache / "train.npz").stat().st_mtime_ns == stamp


def test_a_damaged_cache_is_refused(stage1, tmp_path) -> None:
    _, cache = stage1
    copy = tmp_path / "cache"
    copy.mkdir()
    for f in cache.iterdir():
        (copy / f.name).write_bytes(f.read_bytes())
    raw = bytearray((copy / "val.npz").read_bytes())
    raw[-100] ^= 0xFF
    (copy / "val.npz").write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match="val.npz: missing or does not match"):
        load_cache(copy)


def test_head_run_is_a_whole_network_equal_to_its_head(stage1, tmp_path) -> None:
    """best.pt is the stage-1 encoder + the trained head: the whole network's open-loop
    predictions equal the head's on the cached features; the encoder is untouched."""
    root, cache = stage1
    cfg = HeadConfig(steps=12, batch_size=4, eval_every=4)
    result = train_head("geognn", cache, tmp_path / "head", hops=2, config=cfg, progress=False)
    net = load_network(tmp_path / "head")
    stage = load_network(root / "cnn")
    for k, v in stage.encoder.state_dict().items():
        assert torch.equal(net.encoder.state_dict()[k], v), k
    _, splits = load_cache(cache)
    whole = network_predictions(net, root / "data")
    head = head_predictions(net, splits["test"])
    assert np.array_equal(whole.actions, head.actions)
    assert result["test_accuracy"] == pytest.approx(float((head.actions == head.labels).mean()))
    assert result["protocol"] == "frozen-encoder"
    config = json.loads((tmp_path / "head" / "config.json").read_text())
    assert config["training"]["steps"] == 12 and config["model"]["name"] == "geognn"
    curve = json.loads((tmp_path / "head" / "curve.json").read_text())["rows"]
    assert [r["step"] for r in curve] == [4, 8, 12]


def test_same_seed_same_head_and_resume_matches(stage1, tmp_path, monkeypatch) -> None:
    _, cache = stage1
    cfg = HeadConfig(steps=8, batch_size=4, eval_every=4, seed=3)
    for name in ("a", "b"):
        train_head("graphsage", cache, tmp_path / name, hops=1, config=cfg, progress=False)
    # run "c" dies right after its step-4 checkpoint, then resumes
    real_save = RunDir.save

    def dying_save(self, name, obj):
        real_save(self, name, obj)
        if name == "last.pt" and obj["step"] == 4:
            raise KeyboardInterrupt

    monkeypatch.setattr(RunDir, "save", dying_save)
    with pytest.raises(KeyboardInterrupt):
        train_head("graphsage", cache, tmp_path / "c", hops=1, config=cfg, progress=False)
    monkeypatch.undo()
    train_head("graphsage", cache, tmp_path / "c", hops=1, resume=True, progress=False)
    weights = {n: torch.load(tmp_path / n / "last.pt", weights_only=True)["model"] for n in "abc"}
    for k, v in weights["a"].items():
        assert torch.equal(v, weights["b"][k]) and torch.equal(v, weights["c"][k]), k
    curve = {n: (tmp_path / n / "curve.json").read_text() for n in "ac"}
    assert curve["a"] == curve["c"]
    with pytest.raises(ResumeError, match="lr"):
        train_head("graphsage", cache, tmp_path / "c", hops=1, config={"lr": 0.1}, resume=True,
                   progress=False)  # fmt: skip
    with pytest.raises(ResumeError, match="another model"):
        train_head("magat", cache, tmp_path / "c", hops=1, config={"steps": 9}, resume=True,
                   progress=False)  # fmt: skip


def test_bad_head_config_names_the_field() -> None:
    with pytest.raises(ValueError, match="HeadConfig.steps"):
        HeadConfig(steps=0)
