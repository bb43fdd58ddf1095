"""Data set generation: determinism, resume, validation errors, splits, labels."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest

import mrpp_env
from mrpp_env.datasets import DatasetReader, ShardError, generate_dataset
from mrpp_env.datasets import generate as gen
from mrpp_env.datasets.shards import read_shard, write_shard
from mrpp_env.datasets.stats import dataset_stats, write_report
from mrpp_env.geometry import ACTION_DIRECTIONS
from mrpp_env.planner import move_collides

SMALL = mrpp_env.EnvConfig(n_robots=6, n_obstacles=12)


def _files(root: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(root.iterdir()) if p.suffix == ".shard"}


def _generate(root, dataset="complex-grid", n=30, **kw):
    kw.setdefault("base_config", SMALL)
    kw.setdefault("snapshots_per_shard", 8)
    return generate_dataset(dataset, n, root, progress=False, **kw)


def test_byte_identical_for_any_number_of_workers(tmp_path) -> None:
    _generate(tmp_path / "one", workers=1)
    _generate(tmp_path / "two", workers=2)
    one, two = _files(tmp_path / "one"), _files(tmp_path / "two")
    assert len(one) >= 4 and one == two
    assert (tmp_path / "one" / "manifest.json").read_bytes() == (
        tmp_path / "two" / "manifest.json"
    ).read_bytes()
    _generate(tmp_path / "other", seed=1)
    assert _files(tmp_path / "other") != one


def test_resume_after_interrupted_run_gives_the_same_data(tmp_path, monkeypatch) -> None:
    _generate(tmp_path / "full")
    calls = {"n": 0}
    real = gen.build_shard

    def dying(job):
        if calls["n"] == 2:
            raise KeyboardInterrupt  # killed after two shards
        calls["n"] += 1
        return real(job)

    monkeypatch.setattr(gen, "build_shard", dying)
    with pytest.raises(KeyboardInterrupt):
        _generate(tmp_path / "cut")
    monkeypatch.setattr(gen, "build_shard", real)
    cut = tmp_path / "cut"
    assert len(_files(cut)) == 2
    assert not json.loads((cut / "manifest.json").read_text())["complete"]
    with pytest.raises(ShardError, match="did not finish"):
        DatasetReader(cut)
    # a half-written temp file and a truncated shard, as a kill mid-write could leave
    (cut / ".test-00000.shard.tmp-999").write_bytes(b"partial")
    first = sorted(_files(cut))[0]
    (cut / first).write_bytes((cut / first).read_bytes()[:100])
    summary = _generate(cut)
    assert summary.reused_shards == 1
    assert _files(cut) == _files(tmp_path / "full")
    assert not list(cut.glob(".*.tmp-*"))


def test_folder_with_other_parameters_is_refused(tmp_path) -> None:
    _generate(tmp_path)
    with pytest.raises(ValueError, match="seed=0, not 3"):
        _generate(tmp_path, seed=3)


def test_shards_without_a_manifest_are_refused_not_overwritten(tmp_path) -> None:
    """A deleted manifest.json must not let another run overwrite the shards."""
    _generate(tmp_path)
    before = _files(tmp_path)
    (tmp_path / "manifest.json").unlink()
    with pytest.raises(ValueError, match=r"shard file\(s\) .* but no manifest.json") as error:
        _generate(tmp_path, seed=3)
    assert str(tmp_path) in str(error.value) and "new --out folder" in str(error.value)
    assert _files(tmp_path) == before and not (tmp_path / "manifest.json").exists()
    for path in tmp_path.glob("*.shard"):  # deleting the shards, as the message says
        path.unlink()
    _generate(tmp_path, seed=3)
    assert DatasetReader(tmp_path).manifest["seed"] == 3


def test_corrupted_truncated_and_wrong_version_shards_name_the_file(tmp_path) -> None:
    path = tmp_path / "x.shard"
    write_shard(path, {"a": np.arange(1000, dtype=np.float32)}, {"k": 1})
    arrays, meta = read_shard(path)
    assert meta == {"k": 1} and np.array_equal(arrays["a"], np.arange(1000, dtype=np.float32))
    good = path.read_bytes()
    path.write_bytes(good[:-10])
    with pytest.raises(ShardError, match=r"x\.shard: truncated"):
        read_shard(path)
    flipped = bytearray(good)
    flipped[-5] ^= 0xFF
    path.write_bytes(bytes(flipped))
    with pytest.raises(ShardError, match=r"x\.shard: checksum mismatch"):
        read_shard(path)
    path.write_bytes(good[:8] + struct.pack("<I", 99) + good[12:])
    with pytest.raises(ShardError, match=r"x\.shard: shard format version 99"):
        read_shard(path)
    path.write_bytes(b"NOTASHRD" + good[8:])
    with pytest.raises(ShardError, match="not an mrpp shard"):
        read_shard(path)
    path.write_bytes(b"")
    with pytest.raises(ShardError, match="truncated"):
        read_shard(path)


def test_reader_detects_tampered_shard_and_manifest_version(tmp_path) -> None:
    _generate(tmp_path)
    reader = DatasetReader(tmp_path)
    entry = reader.shards("train")[0]
    shard = tmp_path / entry["file"]
    data = bytearray(shard.read_bytes())
    data[-1] ^= 1
    shard.write_bytes(bytes(data))
    with pytest.raises(ShardError, match=entry["file"]):
        DatasetReader(tmp_path).snapshot("train", 0)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    manifest["format_version"] = 0
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ShardError, match="format version 0.*mrpp generate.*9 action costs"):
        DatasetReader(tmp_path)


def test_splits_are_disjoint_by_world_and_three_one_one(tmp_path) -> None:
    _generate(tmp_path, n=100, snapshots_per_world=2)
    reader = DatasetReader(tmp_path)
    worlds = {}
    for split in ("train", "test", "val"):
        worlds[split] = {reader.snapshot(split, i).world for i in range(reader.split_size(split))}
    assert not (worlds["train"] & worlds["test"] or worlds["train"] & worlds["val"])
    assert not worlds["test"] & worlds["val"]
    assert [len(worlds[s]) for s in ("train", "test", "val")] == [30, 10, 10]
    assert sum(reader.split_size(s) for s in ("train", "test", "val")) == len(reader) == 100


@pytest.mark.parametrize("source", ["snapshot", "rollout"])
def test_stored_labels_and_observations_equal_the_envs(tmp_path, source) -> None:
    _generate(tmp_path, dataset="simple-random", n=10, source=source, snapshots_per_world=5)
    reader = DatasetReader(tmp_path)
    assert reader.config.map_type == "simple" and reader.config.placement == "random"
    checked = 0
    for i in range(reader.split_size("train")):
        snap = reader.snapshot("train", i)
        env = mrpp_env.parallel_env(reader.config)
        layout = mrpp_env.WorldLayout(snap.obstacles, snap.starts, snap.goals)
        obs, infos = env.reset(options={"layout": layout})
        if source == "rollout":  # replay the expert episode up to the stored step
            for _ in range(snap.step):
                obs, _, _, _, infos = env.step({a: infos[a]["expert_action"] for a in env.agents})
        team = snap.observations()
        for row, robot in enumerate(team.robot_ids):
            agent = f"robot_{robot}"
            assert infos[agent]["expert_action"] == snap.labels[robot]
            for key in ("local_map", "lidar", "goal", "neighbor_mask", "neighbor_offset"):
                np.testing.assert_array_equal(getattr(team, key)[row], obs[agent][key])
            checked += 1
        graph = snap.graph()
        assert graph.num_nodes == len(team.robot_ids)
        _check_costs(env, snap)
    assert checked >= 6


def _check_costs(env, snap) -> None:
    """Stored action costs = l_step + the env's geodesic distance after each move (inf
    for a colliding move), and the label is their argmin over the moves."""
    cfg = env.config
    for robot in np.flatnonzero(snap.active):
        costs = snap.costs[robot].astype(np.float64)
        moves = snap.positions[robot] + cfg.l_step * ACTION_DIRECTIONS
        expected = cfg.l_step + env.distance_field.distance(moves, np.full(9, robot))
        blocked = move_collides(
            snap.positions[robot : robot + 1],
            snap.obstacles,
            cfg.arena_size,
            cfg.robot_radius,
            cfg.l_step,
        )[0]
        expected[blocked] = np.inf
        np.testing.assert_allclose(costs, expected, rtol=1e-6)
        assert np.isfinite(costs[:8]).any()
        assert snap.labels[robot] == int(np.argmin(costs[:8]))
    assert np.isnan(snap.costs[~snap.active]).all()


def test_rollout_snapshots_replay_from_their_world(tmp_path) -> None:
    """Rollout states are stored with the episode's start world, not re-placed."""
    _generate(tmp_path, n=10, source="rollout", snapshots_per_world=5)
    reader = DatasetReader(tmp_path)
    snaps = [reader.snapshot("train", i) for i in range(reader.split_size("train"))]
    assert any(s.step > 0 for s in snaps)
    assert all(s.active.any() for s in snaps)
    assert all((s.labels[~s.active] == -1).all() for s in snaps)


def test_grid_data_sets_have_more_neighbours(tmp_path) -> None:
    _generate(tmp_path / "grid", dataset="simple-grid", n=40, base_config=None)
    _generate(tmp_path / "rand", dataset="simple-random", n=40, base_config=None)
    grid = dataset_stats(tmp_path / "grid")["splits"]["train"]
    rand = dataset_stats(tmp_path / "rand")["splits"]["train"]
    # 15 robots on a 3 m lattice: interior robots have 8 lattice neighbours, but a
    # compact team of 15 has at most 4 interior robots, so the median is 4-5, not 8.
    assert 3 <= grid["median_degree"] <= 8
    assert max(i for i, c in enumerate(grid["degree_histogram"]) if c) == 8
    assert grid["mean_degree"] >= 1.5 * rand["mean_degree"]


def test_report_and_cli(tmp_path, capsys) -> None:
    from mrpp_env.cli import main

    out = tmp_path / "ds"
    args = ["generate", "--dataset", "complex-random", "--snapshots", "12", "--out", str(out)]
    assert main([*args, "--workers", "2", "--snapshots-per-shard", "4"]) == 0
    text = capsys.readouterr().out
    assert "snapshots/s" in text and "KiB/snapshot" in text and "mean neighbour degree" in text
    assert main(["dataset-stats", str(out)]) == 0
    paths = write_report(out)
    assert {p.name for p in paths} >= {"stats.json", "stats.md"}
    stats = json.loads((out / "stats.json").read_text())
    assert sum(stats["splits"]["train"]["label_histogram"]) == stats["splits"]["train"]["robots"]
    assert main([*args, "--snapshots", "0"]) == 2
    assert "snapshots must be an integer >= 1, got 0" in capsys.readouterr().err
