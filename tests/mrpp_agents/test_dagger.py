"""DAgger (mrpp_agents.dagger): determinism, resume, split hygiene, labels, errors, CLI."""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import mrpp_env  # noqa: E402
from mrpp_agents.bc.config import TrainConfig  # noqa: E402
from mrpp_agents.bc.train import train  # noqa: E402
from mrpp_agents.cli import main  # noqa: E402
from mrpp_agents.dagger import (  # noqa: E402
    DAGGER_STREAM,
    DaggerConfig,
    ExpertMixture,
    beta_schedule,
    dagger,
    round_folder,
)
from mrpp_agents.dagger import run as dagger_run  # noqa: E402
from mrpp_agents.data.loading import MultiRootDataset  # noqa: E402
from mrpp_agents.evaluation.worlds import EVAL_STREAM  # noqa: E402
from mrpp_agents.runs.rundir import ResumeError  # noqa: E402
from mrpp_env import obstacle_memory  # noqa: E402
from mrpp_env.datasets import DatasetReader, generate_dataset  # noqa: E402
from mrpp_env.datasets.families import DATASETS  # noqa: E402
from mrpp_env.datasets.shards import read_shard  # noqa: E402
from mrpp_env.env import MRPPParallelEnv  # noqa: E402

ENV = mrpp_env.EnvConfig(n_robots=4, n_obstacles=8, max_cycles=12)
TINY = DaggerConfig(rounds=2, episodes_per_round=3, steps_per_round=3, batch_size=4, val_maps=2)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("dagger")
    generate_dataset(
        "simple-grid", 40, root / "data", base_config=ENV, snapshots_per_shard=8, progress=False
    )
    config = TrainConfig(epochs=1, iterations=3, batch_size=4, seed=0)
    train("cnn", root / "data", root / "bc", hops=2, config=config, progress=False)
    return root / "data", root / "bc"


def _rows(run):
    rows = list(csv.DictReader((run / "rounds.csv").read_text().splitlines()))
    for row in rows:
        row.pop("seconds")
    return rows


def _weights(run, name="last.pt"):
    state = torch.load(run / name, weights_only=True)
    return state.get("model", state)


def _same_weights(a, b) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def _shard_hashes(run):
    return {
        str(p.relative_to(run)): p.read_bytes() for p in sorted((run / "data").rglob("*.shard"))
    }


def test_run_directory_rounds_and_aggregate(setup, tmp_path) -> None:
    data, bc = setup
    result = dagger(bc, data, tmp_path / "run", TINY, progress=False)
    run = tmp_path / "run"
    for name in ("config.json", "best.pt", "last.pt", "rounds.csv", "progress.json"):
        assert (run / name).is_file(), name
    rows = _rows(run)
    assert [int(r["round"]) for r in rows] == [0, 1, 2] and result["rounds"] == 2
    expert_train = DatasetReader(data).split_size("train")
    sizes = [int(r["aggregate_snapshots"]) for r in rows]
    new = [int(r["new_snapshots"]) for r in rows]
    assert sizes[0] == expert_train and new[0] == 0
    assert all(n > 0 for n in new[1:])
    assert sizes == list(np.cumsum(new) + expert_train)
    for k in (1, 2):
        manifest = json.loads((round_folder(run, k) / "manifest.json").read_text())
        assert manifest["source"] == "dagger" and manifest["complete"]
        info = manifest["dagger"]
        assert info["round"] == k and info["beta"] == 0.0 and info["safety"] is True
        assert info["init"] == str(bc) and len(info["policy_sha256"]) == 64
        assert info["stream"] == DAGGER_STREAM
    # round 1 is collected with the init's weights, round 2 with the trained ones
    sha = [
        json.loads((round_folder(run, k) / "manifest.json").read_text())["dagger"]["policy_sha256"]
        for k in (1, 2)
    ]
    assert sha[0] != sha[1]
    assert list((run / "tensorboard").iterdir())
    stored = json.loads((run / "config.json").read_text())
    assert DaggerConfig.from_json(stored["training"]["dagger"]) == TINY


def test_same_seed_same_run(setup, tmp_path) -> None:
    data, bc = setup
    dagger(bc, data, tmp_path / "a", TINY, progress=False)
    dagger(bc, data, tmp_path / "b", TINY, progress=False)
    assert _rows(tmp_path / "a") == _rows(tmp_path / "b")
    assert _same_weights(_weights(tmp_path / "a"), _weights(tmp_path / "b"))
    assert _shard_hashes(tmp_path / "a") == _shard_hashes(tmp_path / "b")
    other = DaggerConfig(**{**TINY.to_json(), "seed": 1, "rounds": 1})
    dagger(bc, data, tmp_path / "c", other, progress=False)
    assert _shard_hashes(tmp_path / "c") != {
        k: v for k, v in _shard_hashes(tmp_path / "a").items() if "round-001" in k
    }


def test_augment_d4_trains_on_turned_snapshots_and_is_stored(setup, tmp_path) -> None:
    """``augment="d4"`` changes only the training draws: the same collection with the
    init's weights, other weights after training, bit-identical on a rerun; the default
    stores no ``augment`` key (earlier runs and preset hashes unchanged)."""
    data, bc = setup
    one = DaggerConfig(**{**TINY.to_json(), "rounds": 1})
    turned = DaggerConfig(**{**one.to_json(), "augment": "d4"})
    dagger(bc, data, tmp_path / "plain", one, progress=False)
    dagger(bc, data, tmp_path / "d4", turned, progress=False)
    dagger(bc, data, tmp_path / "d4-again", turned, progress=False)
    collected = ("episodes", "new_snapshots", "aggregate_snapshots", "on_policy_accuracy")
    plain, d4 = _rows(tmp_path / "plain")[1], _rows(tmp_path / "d4")[1]
    assert {k: plain[k] for k in collected} == {k: d4[k] for k in collected}
    assert not _same_weights(_weights(tmp_path / "plain"), _weights(tmp_path / "d4"))
    assert _same_weights(_weights(tmp_path / "d4"), _weights(tmp_path / "d4-again"))
    stored = json.loads((tmp_path / "d4" / "config.json").read_text())["training"]["dagger"]
    assert stored["augment"] == "d4" and DaggerConfig.from_json(stored) == turned
    assert "augment" not in one.to_json()
    with pytest.raises(ValueError, match="DaggerConfig.augment"):
        DaggerConfig(augment="d8")


def test_resume_after_a_round_and_mid_round_equals_one_run(setup, tmp_path, monkeypatch) -> None:
    data, bc = setup
    dagger(bc, data, tmp_path / "full", TINY, progress=False)
    # (1) stopped after round 1, resumed to 2 rounds (the only settings change)
    one = DaggerConfig(**{**TINY.to_json(), "rounds": 1})
    dagger(bc, data, tmp_path / "split", one, progress=False)
    dagger(bc, data, tmp_path / "split", {"rounds": 2}, resume=True, progress=False)
    # (2) killed in round 2 after its collection, before its training finished
    dagger(bc, data, tmp_path / "killed", one, progress=False)

    def crash(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(dagger_run, "train_epoch", crash)
    with pytest.raises(KeyboardInterrupt):
        dagger(bc, data, tmp_path / "killed", {"rounds": 2}, resume=True, progress=False)
    monkeypatch.undo()
    assert (round_folder(tmp_path / "killed", 2) / "manifest.json").is_file()
    dagger(bc, data, tmp_path / "killed", {"rounds": 2}, resume=True, progress=False)
    full = _weights(tmp_path / "full")
    for name in ("split", "killed"):
        assert _rows(tmp_path / name) == _rows(tmp_path / "full"), name
        assert _same_weights(_weights(tmp_path / name), full), name
        assert _same_weights(
            _weights(tmp_path / name, "best.pt"), _weights(tmp_path / "full", "best.pt")
        )
        assert _shard_hashes(tmp_path / name) == _shard_hashes(tmp_path / "full"), name


def test_step_control_continues_bc_on_the_expert_data_alone(setup, tmp_path) -> None:
    """``episodes_per_round=0``: the same rounds, steps and validation with nothing
    collected — weights equal to BC's ``best.pt`` continued by the same Adam steps on
    the expert train split (what removes only DAgger's on-policy data)."""
    from mrpp_agents.bc.steps import train_epoch
    from mrpp_agents.runs.checkpoint import load_network
    from mrpp_agents.runs.rundir import deterministic

    data, bc = setup
    control = DaggerConfig(**{**TINY.to_json(), "episodes_per_round": 0})
    assert not control.collects and TINY.collects
    dagger(bc, data, tmp_path / "control", control, progress=False)
    rows = _rows(tmp_path / "control")
    expert_train = DatasetReader(data).split_size("train")
    assert [int(r["round"]) for r in rows] == [0, 1, 2]
    assert {int(r["aggregate_snapshots"]) for r in rows} == {expert_train}
    assert {int(r["new_snapshots"]) for r in rows} == {0}
    assert all(r["on_policy_accuracy"] == "nan" for r in rows[1:])
    assert not (tmp_path / "control" / "data").exists() or not any(
        (tmp_path / "control" / "data").iterdir()
    )
    # the same steps by hand: BC's network, one Adam, train_epoch per round on the expert data
    with deterministic("cpu"):
        net = load_network(bc, "best.pt")
        opt = torch.optim.Adam(net.parameters(), lr=control.lr, weight_decay=control.weight_decay)
        steps = TrainConfig(
            iterations=control.steps_per_round,
            batch_size=control.batch_size,
            lr=control.lr,
            weight_decay=control.weight_decay,
            seed=control.seed,
        )
        expert = MultiRootDataset([data], "train")
        for k in (1, 2):
            train_epoch(net, opt, expert, steps, k, torch.device("cpu"), None)
    assert _same_weights(_weights(tmp_path / "control"), net.state_dict())
    # a resumed control equals one run
    one = DaggerConfig(**{**control.to_json(), "rounds": 1})
    dagger(bc, data, tmp_path / "split", one, progress=False)
    dagger(bc, data, tmp_path / "split", {"rounds": 2}, resume=True, progress=False)
    assert _rows(tmp_path / "split") == rows
    assert _same_weights(_weights(tmp_path / "split"), net.state_dict())
    with pytest.raises(ValueError, match="DaggerConfig.episodes_per_round"):
        DaggerConfig(episodes_per_round=-1)


def test_resume_refuses_settings_it_cannot_honour(setup, tmp_path) -> None:
    data, bc = setup
    dagger(
        bc, data, tmp_path / "run", DaggerConfig(**{**TINY.to_json(), "rounds": 1}), progress=False
    )
    with pytest.raises(ResumeError, match="beta"):
        dagger(bc, data, tmp_path / "run", {"beta": "0.5"}, resume=True, progress=False)
    with pytest.raises(ValueError, match="already holds|exists|resume"):
        dagger(bc, data, tmp_path / "run", TINY, progress=False)


def test_resume_refuses_a_round_folder_that_is_not_this_runs(setup, tmp_path) -> None:
    """Provenance: a finished round's folder is verified against the run on resume
    (seed, round, run config hash, collecting weights, manifest and shard SHA-256)."""
    data, bc = setup
    one = DaggerConfig(**{**TINY.to_json(), "rounds": 1})
    run, other = tmp_path / "run", tmp_path / "other"
    dagger(bc, data, run, one, progress=False)
    dagger(bc, data, other, DaggerConfig(**{**one.to_json(), "seed": 1}), progress=False)
    mine = round_folder(run, 1)
    shutil.move(mine, tmp_path / "mine")
    shutil.copytree(round_folder(other, 1), mine)  # a valid round folder of seed 1's run
    with pytest.raises(
        ResumeError, match=r"round-001/manifest.json: seed 1, but this run's seed is 0"
    ):
        dagger(bc, data, run, {"rounds": 2}, resume=True, progress=False)
    shutil.rmtree(mine)
    shutil.copytree(tmp_path / "mine", mine)
    manifest = mine / "manifest.json"
    original = manifest.read_text()
    # the collecting weights of another policy
    edited = json.loads(original)
    edited["dagger"]["policy_sha256"] = "0" * 64
    manifest.write_text(json.dumps(edited))
    with pytest.raises(ResumeError, match=r"round-001/manifest.json: dagger.policy_sha256 '0000"):
        dagger(bc, data, run, {"rounds": 2}, resume=True, progress=False)
    # every plan field kept, but not the manifest this run wrote
    edited = json.loads(original)
    edited["label_histogram"] = [0] * len(edited["label_histogram"])
    manifest.write_text(json.dumps(edited))
    with pytest.raises(ResumeError, match=r"round-001/manifest.json: SHA-256 .* last.pt"):
        dagger(bc, data, run, {"rounds": 2}, resume=True, progress=False)
    # a shard that is not the one its manifest lists
    manifest.write_text(original)
    shard = mine / "train-00000.shard"
    shard.write_bytes((round_folder(other, 1) / "train-00000.shard").read_bytes())
    with pytest.raises(ResumeError, match=r"train-00000.shard: SHA-256 differs from"):
        dagger(bc, data, run, {"rounds": 2}, resume=True, progress=False)
    shutil.rmtree(mine)
    shutil.copytree(tmp_path / "mine", mine)
    result = dagger(bc, data, run, {"rounds": 2}, resume=True, progress=False)
    assert result["rounds"] == 2


def test_collection_worlds_are_never_evaluation_or_data_set_worlds(setup, tmp_path) -> None:
    streams = {spec.stream for spec in DATASETS.values()}
    assert DAGGER_STREAM not in streams and DAGGER_STREAM != EVAL_STREAM
    assert max(streams) < EVAL_STREAM < DAGGER_STREAM
    data, bc = setup
    dagger(
        bc, data, tmp_path / "run", DaggerConfig(**{**TINY.to_json(), "rounds": 1}), progress=False
    )
    folder = round_folder(tmp_path / "run", 1)
    collected = set()
    for shard in sorted(folder.glob("*.shard")):
        arrays, meta = read_shard(shard)
        assert meta["split"] == "train"
        collected |= {obstacles.tobytes() for obstacles in arrays["obstacles"]}
    evaluation = {
        mrpp_env.generate_world(ENV, np.random.default_rng([s, EVAL_STREAM, m])).obstacles.tobytes()
        for s in (0, 1)
        for m in range(3)
    }
    assert not collected & evaluation


def test_aggregate_never_mixes_splits(setup, tmp_path) -> None:
    data, bc = setup
    dagger(
        bc, data, tmp_path / "run", DaggerConfig(**{**TINY.to_json(), "rounds": 1}), progress=False
    )
    rounds = round_folder(tmp_path / "run", 1)
    assert {p.name.split("-")[0] for p in rounds.glob("*.shard")} == {"train"}
    reader = DatasetReader(data)
    for split in ("train", "test", "val"):
        both = MultiRootDataset([data, rounds], split)
        extra = DatasetReader(rounds).split_size(split)
        assert len(both) == reader.split_size(split) + extra
        assert (extra > 0) == (split == "train")
    # every training sample of the aggregate is a training snapshot of one of the roots
    both = MultiRootDataset([data, rounds], "train")
    expert = reader.split_size("train")
    for i in (0, expert - 1, expert, len(both) - 1):
        root = data if i < expert else rounds
        j = i if i < expert else i - expert
        assert np.array_equal(
            both.snapshot(i).positions, DatasetReader(root).snapshot("train", j).positions
        )
    with pytest.raises(ValueError, match="n_robots"):
        other = tmp_path / "other"
        generate_dataset(
            "simple-grid", 10, other, base_config=ENV.replace(n_robots=3), progress=False
        )
        MultiRootDataset([data, other], "train")


def test_recorded_labels_are_the_env_experts_on_the_recorded_states(setup, tmp_path) -> None:
    """Replay every collected episode in a fresh env with the recorded executed actions:
    each recorded state is the env's state and its labels the env's expert labels."""
    data, bc = setup
    cfg = DaggerConfig(**{**TINY.to_json(), "rounds": 1, "safety": False, "beta": "0.5"})
    dagger(bc, data, tmp_path / "run", cfg, progress=False)
    folder = round_folder(tmp_path / "run", 1)
    config = DatasetReader(folder).config
    checked = 0
    for shard in sorted(folder.glob("*.shard")):
        arrays, meta = read_shard(shard)
        for e in meta["worlds"]:
            rows = np.flatnonzero(arrays["world_ids"][arrays["world_row"]] == e)
            rng = np.random.default_rng([cfg.seed, DAGGER_STREAM, 1, e])
            layout = mrpp_env.generate_world(config, rng)
            env = MRPPParallelEnv(config.replace(expert_labels=True))
            _, infos = env.reset(options={"layout": layout})
            for r in rows:
                assert np.array_equal(arrays["positions"][r], env.positions)
                for agent in env.agents:
                    i = env.possible_agents.index(agent)
                    assert arrays["labels"][r, i] == infos[agent]["expert_action"]
                    assert arrays["active"][r, i]
                    checked += 1
                actions = {
                    a: int(arrays["executed_actions"][r, env.possible_agents.index(a)])
                    for a in env.agents
                }
                _, _, _, _, infos = env.step(actions)
            assert not env.agents or env.num_steps == config.max_cycles
    assert checked > 0


def test_expert_mixture_beta_one_executes_the_expert(setup, tmp_path) -> None:
    data, bc = setup
    cfg = DaggerConfig(**{**TINY.to_json(), "rounds": 1, "safety": False, "beta": "1"})
    dagger(bc, data, tmp_path / "run", cfg, progress=False)
    row = _rows(tmp_path / "run")[1]
    assert float(row["executed_expert"]) == 1.0
    with pytest.raises(ValueError, match="beta"):
        ExpertMixture(None, 1.5, np.random.default_rng(0))


def test_beta_schedules_and_bad_settings() -> None:
    assert beta_schedule("0", 3) == (0.0, 0.0, 0.0)
    assert beta_schedule("exp:0.5", 3) == (0.5, 0.25, 0.125)
    assert beta_schedule("0.5,0.2", 3) == (0.5, 0.2, 0.2)
    for bad in ("", "x", "1.5", "exp:2", "exp:0.5,0.2", "0.5,-1", "nan"):
        with pytest.raises(ValueError, match="DaggerConfig.beta"):
            beta_schedule(bad, 2)
    with pytest.raises(ValueError, match="DaggerConfig.rounds"):
        DaggerConfig(rounds=0)
    with pytest.raises(ValueError, match="DaggerConfig.lr"):
        DaggerConfig(lr=-1.0)


def test_bad_init_or_data_is_a_clear_error(setup, tmp_path) -> None:
    data, bc = setup
    with pytest.raises(ValueError, match="init"):
        dagger(tmp_path / "missing-run", data, tmp_path / "a", TINY, progress=False)
    with pytest.raises(ValueError, match="init"):
        dagger("nonexistent-pretrained", data, tmp_path / "b", TINY, progress=False)
    with pytest.raises(ValueError, match="data"):
        dagger(bc, tmp_path / "no-data", tmp_path / "c", TINY, progress=False)
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="empty"):
        dagger(bc, tmp_path / "empty", tmp_path / "d", TINY, progress=False)
    other = tmp_path / "other"
    generate_dataset("simple-grid", 10, other, base_config=ENV.replace(r_com=3.0), progress=False)
    with pytest.raises(ValueError, match="r_com"):
        dagger(bc, other, tmp_path / "e", TINY, progress=False)
    assert not any((tmp_path / n).exists() for n in "abcde")


def test_cli_runs_and_reports_bad_input(setup, tmp_path, capsys) -> None:
    data, bc = setup
    base = ["dagger", "--data", str(data), "--rounds", "1", "--episodes-per-round", "2"]
    base += ["--steps-per-round", "2", "--batch-size", "4", "--val-maps", "2"]
    assert main([*base, "--init", str(bc), "--out", str(tmp_path / "run")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["rounds"] == 1 and out["final"]["round"] == 1
    assert main([*base, "--init", str(tmp_path / "nope"), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mrpp: error:") and "nope" in err and "--init" in err
    bad_data = ["--data", str(tmp_path / "nodata")]
    assert main([*base, *bad_data, "--init", str(bc), "--out", str(tmp_path / "y")]) == 2
    err = capsys.readouterr().err
    assert "nodata" in err and "--data" in err
    assert main([*base, "--beta", "2", "--init", str(bc), "--out", str(tmp_path / "z")]) == 2
    assert "--beta" in capsys.readouterr().err


def test_collected_states_keep_the_learners_own_obstacle_memory(tmp_path) -> None:
    """With ``memory_scale`` the aggregate stores each collected state's obstacle memory
    — the env's, on the learner's own route — and the rounds train on it."""
    env_config = ENV.replace(memory_scale=2)
    generate_dataset("simple-grid", 24, tmp_path / "data", base_config=env_config,
                     source="rollout", snapshots_per_world=4, progress=False)  # fmt: skip
    config = TrainConfig(epochs=1, iterations=2, batch_size=4, seed=0)
    train("cnn", tmp_path / "data", tmp_path / "bc", config=config, progress=False)
    cfg = DaggerConfig(**{**TINY.to_json(), "rounds": 1, "safety": False})
    dagger(tmp_path / "bc", tmp_path / "data", tmp_path / "run", cfg, progress=False)
    folder = round_folder(tmp_path / "run", 1)
    reader = DatasetReader(folder)
    assert reader.config.memory_scale == 2
    checked = 0
    for shard in sorted(folder.glob("*.shard")):
        arrays, meta = read_shard(shard)
        for e in meta["worlds"][:1]:
            rows = np.flatnonzero(arrays["world_ids"][arrays["world_row"]] == e)
            rng = np.random.default_rng([cfg.seed, DAGGER_STREAM, 1, e])
            env = MRPPParallelEnv(reader.config.replace(expert_labels=True))
            env.reset(options={"layout": mrpp_env.generate_world(reader.config, rng)})
            for r in rows:
                live = arrays["active"][r]
                memory = obstacle_memory.unpack(arrays["memory"][r], env_config.memory_grid_size)
                np.testing.assert_array_equal(memory[live], env.memory[live])
                checked += int(memory[live].any())
                executed = arrays["executed_actions"][r]
                env.step({a: int(executed[env.possible_agents.index(a)]) for a in env.agents})
    assert checked > 0
