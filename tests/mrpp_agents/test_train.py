"""Behaviour cloning runs and checkpoints: files, determinism, resume, safe loading."""

from __future__ import annotations

import csv
import json
import pickle
from dataclasses import replace

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from checkpoint_support import tiny_dataset  # noqa: E402

import mrpp_env  # noqa: E402
from mrpp_agents import load_policy, make_policy  # noqa: E402
from mrpp_agents.bc.config import TrainConfig  # noqa: E402
from mrpp_agents.bc.train import train  # noqa: E402
from mrpp_agents.runs.checkpoint import CheckpointError, load_network, record_checksums  # noqa: E402
from mrpp_agents.runs.rundir import ResumeError  # noqa: E402

TINY = TrainConfig(epochs=2, iterations=3, batch_size=4, seed=0)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return tiny_dataset(tmp_path_factory.mktemp("data"))


def _weights(run):
    return torch.load(run / "best.pt", weights_only=True)


def test_run_directory_contents(data, tmp_path) -> None:
    result = train("geognn", data, tmp_path / "run", hops=2, config=TINY, progress=False)
    run = tmp_path / "run"
    for name in ("config.json", "best.pt", "last.pt", "metrics.csv", "test_metrics.json"):
        assert (run / name).is_file(), name
    assert list((run / "tensorboard").iterdir())
    rows = list(csv.DictReader((run / "metrics.csv").read_text().splitlines()))
    assert [int(r["epoch"]) for r in rows] == [1, 2]
    assert 0.0 <= result["test_accuracy"] <= 1.0 and result["test_robots"] > 0
    assert json.loads((run / "test_metrics.json").read_text()) == result
    config = json.loads((run / "config.json").read_text())
    assert config["model"]["name"] == "geognn" and config["training"]["iterations"] == 3


def test_same_seed_same_run_and_resume_matches(data, tmp_path) -> None:
    cfg = TrainConfig(epochs=3, iterations=3, batch_size=4, seed=1)
    train("graphsage", data, tmp_path / "a", hops=1, config=cfg, progress=False)
    train("graphsage", data, tmp_path / "b", hops=1, config=cfg, progress=False)
    for k, v in _weights(tmp_path / "a").items():
        assert torch.equal(v, _weights(tmp_path / "b")[k]), k
    # interrupted after 1 epoch, then resumed to 3
    short = TrainConfig(epochs=1, iterations=3, batch_size=4, seed=1)
    train("graphsage", data, tmp_path / "c", hops=1, config=short, progress=False)
    train("graphsage", data, tmp_path / "c", hops=1, config=cfg, resume=True, progress=False)
    last_a = torch.load(tmp_path / "a" / "last.pt", weights_only=True)["model"]
    last_c = torch.load(tmp_path / "c" / "last.pt", weights_only=True)["model"]
    for k, v in last_a.items():
        assert torch.equal(v, last_c[k]), k
    assert (tmp_path / "a" / "metrics.csv").read_text().count("\n") == (
        tmp_path / "c" / "metrics.csv"
    ).read_text().count("\n")


def test_checkpoint_round_trip_gives_identical_logits(data, tmp_path) -> None:
    train("magat", data, tmp_path / "run", hops=2, config=TINY, progress=False)
    net = load_network(tmp_path / "run")
    fresh = make_policy("magat", hops=2, map_size=40)
    fresh.net.load_state_dict(_weights(tmp_path / "run"))
    env = mrpp_env.parallel_env(n_robots=5, n_obstacles=10, placement="grid")
    obs, infos = env.reset(seed=3)
    graph = env.communication_graph()
    policy = load_policy(tmp_path / "run")
    a = policy.logits(obs, graph)
    b = fresh.logits(obs, graph)
    np.testing.assert_array_equal(a, b)
    assert net.training is False
    assert set(policy(obs, infos)) == set(env.agents)


def test_unsafe_corrupted_and_mismatched_checkpoints_are_refused(data, tmp_path) -> None:
    run = tmp_path / "run"
    train("cnn", data, run, hops=2, config=TINY, progress=False)

    class Boom:
        def __reduce__(self):
            return (print, ("this would run code",))

    with open(run / "best.pt", "wb") as f:
        pickle.dump({"weight": Boom()}, f)
    with pytest.raises(CheckpointError, match="best.pt: checksum mismatch"):
        load_policy(run)
    record_checksums(run, ["best.pt"])  # past the checksum: progress.json's binding refuses
    with pytest.raises(CheckpointError, match="best.pt: not the checkpoint .*progress.json"):
        load_policy(run)
    (run / "progress.json").unlink()  # past the records too: the loader still refuses
    with pytest.raises(CheckpointError, match="best.pt: refused .* pickled"):
        load_policy(run)
    torch.save({"weight": Boom()}, run / "best.pt")
    record_checksums(run, ["best.pt"])
    with pytest.raises(CheckpointError, match="refused"):
        load_policy(run)
    (run / "best.pt").write_bytes(b"\x00garbage")
    record_checksums(run, ["best.pt"])
    with pytest.raises(CheckpointError, match="not a readable torch checkpoint"):
        load_policy(run)
    other = tmp_path / "other"
    train("geognn", data, other, hops=1, config=TINY, progress=False)
    (run / "best.pt").write_bytes((other / "best.pt").read_bytes())
    record_checksums(run, ["best.pt"])
    with pytest.raises(CheckpointError, match="do not match the architecture"):
        load_policy(run)
    with pytest.raises(CheckpointError, match="no run config"):
        load_policy(tmp_path)


def test_resume_refuses_what_it_cannot_honour(data, tmp_path, capsys) -> None:
    """``mrpp train --resume --lr 0.5`` was accepted, config.json said 0.5 and training
    kept 1e-3. Now: refused, naming the setting, config.json unchanged."""
    run = tmp_path / "run"
    short = TrainConfig(epochs=1, iterations=3, batch_size=4, seed=0)
    train("cnn", data, run, hops=2, config=short, progress=False)
    before = (run / "config.json").read_text()
    message = r"cannot change lr \(stored 0.001, given 0.5\)"
    with pytest.raises(ResumeError, match=message):
        train("cnn", data, run, hops=2, config={"lr": 0.5}, resume=True, progress=False)
    with pytest.raises(ResumeError, match=message):
        train("cnn", data, run, config=replace(short, lr=0.5), resume=True, progress=False)
    with pytest.raises(ResumeError, match="another network"):
        train("cnn", data, run, model_options={"features": 64}, resume=True, progress=False)
    assert (run / "config.json").read_text() == before
    train("cnn", data, run, config={"epochs": 2}, resume=True, progress=False)  # honoured
    with pytest.raises(ResumeError, match="2 epochs are already done"):
        train("cnn", data, run, config={"epochs": 1}, resume=True, progress=False)
    with pytest.raises(CheckpointError, match="already holds a run"):
        train("cnn", data, run, hops=2, config=short, progress=False)
    from mrpp_agents.cli import main

    capsys.readouterr()
    args = ["train", "--model", "cnn", "--data", str(data), "--out", str(run), "--resume"]
    args += ["--epochs", "2", "--iterations", "3", "--batch-size", "4", "--lr", "0.5"]
    assert main(args) == 2
    assert "cannot change lr" in capsys.readouterr().err
    stored = json.loads((run / "config.json").read_text())
    assert stored["training"]["lr"] == 1e-3 and stored["training"]["epochs"] == 2
    assert json.loads(before)["training"]["epochs"] == 1


def test_resume_without_settings_uses_the_stored_ones(data, tmp_path) -> None:
    """``config=None`` on resume = the stored settings; an honoured change (more
    epochs, as a mapping) is applied and recorded; the result equals one long run."""
    cfg = TrainConfig(epochs=2, iterations=3, batch_size=4, seed=2)
    train("graphsage", data, tmp_path / "long", hops=1, config=cfg, progress=False)
    run = tmp_path / "run"
    train("graphsage", data, run, hops=1, config=replace(cfg, epochs=1), progress=False)
    # nothing given: the stored settings, and the stored network (hops=1, not 2)
    train("graphsage", data, run, hops=None, config=None, resume=True, progress=False)
    train("graphsage", data, run, hops=1, config={"epochs": 2}, resume=True, progress=False)
    stored = json.loads((run / "config.json").read_text())
    assert TrainConfig.from_json(stored["training"]) == cfg
    assert stored["resumes"] == [
        {"at": {"epoch": 1}, "changed": {}},
        {"at": {"epoch": 1}, "changed": {"epochs": [1, 2]}},
    ]
    for k, v in _weights(tmp_path / "long").items():
        assert torch.equal(v, _weights(run)[k]), k
    rows = (run / "metrics.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows] == ["epoch", "1", "2"]


def test_bad_training_config_names_the_field() -> None:
    with pytest.raises(ValueError, match=r"TrainConfig.iterations must be an integer >= 1, got 0"):
        TrainConfig(iterations=0)
    with pytest.raises(ValueError, match="TrainConfig.lr"):
        TrainConfig(lr=float("nan"))


def test_train_cli(data, tmp_path, capsys) -> None:
    from mrpp_agents.cli import main

    args = ["train", "--model", "geognn", "--hops", "1", "--data", str(data)]
    args += ["--out", str(tmp_path / "run"), "--epochs", "1", "--iterations", "2"]
    args += ["--option", "angular_basis=fourier", "--batch-size", "4"]
    assert main(args) == 0
    out = capsys.readouterr().out
    result = json.loads(out[out.index("{") :])
    assert result["model"] == "geognn" and result["hops"] == 1
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert "fourier" in json.dumps(config["model"])


def test_trained_run_evaluates_in_closed_loop(data, tmp_path) -> None:
    from mrpp_agents.evaluation.closed_loop import evaluate

    run = tmp_path / "run"
    train("ggnn", data, run, hops=1, config=TINY, progress=False)
    small = mrpp_env.EnvConfig(n_robots=5, n_obstacles=10)
    kwargs = dict(map_type="simple", maps=2, seed=0, base_config=small, progress=False)
    safe = evaluate(run, safety=True, **kwargs).summary
    raw = evaluate(run, safety=False, **kwargs).summary
    assert 0.0 <= safe["success_rate"]["value"] <= 1.0
    assert safe["collisions_per_robot"]["value"] <= raw["collisions_per_robot"]["value"]
