"""Atomic run folders (mrpp_agents.runs.rundir): a run killed after any write leaves a folder
that describes the checkpoint it holds, and its resume finishes the run an
uninterrupted one would have (fine-tuning, behaviour cloning, DAgger).

A "kill" is a :class:`Killed` raised in place of the (k+1)-th ``os.replace`` into the run
folder or a folder inside it (every file of a run is written to a temporary name and
renamed into place), so the folder is left exactly as a SIGKILL after the k-th write
would leave it.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import json
import os
from pathlib import Path

import pytest
import torch

import mrpp_env
from mrpp_agents.bc.config import TrainConfig
from mrpp_agents.bc.train import train
from mrpp_agents.dagger import DaggerConfig, dagger, round_folder
from mrpp_agents.dagger import run as dagger_run
from mrpp_agents.dagger.collect import state_sha256
from mrpp_agents.rl import FinetuneConfig, finetune
from mrpp_agents.rl import validation as rl_validation
from mrpp_agents.runs.checkpoint import (
    CheckpointError,
    load_checkpoint,
    load_network,
    sha256_file,
)
from mrpp_env.datasets import generate_dataset

INIT = "geognn-pretrained"


class Killed(BaseException):
    """The injected kill (a BaseException: no ``except Exception`` swallows it)."""


@contextlib.contextmanager
def kill_after(folder: Path, k: int | None, writes: list[str] | None = None):
    """Raise :class:`Killed` instead of the (k+1)-th rename into ``folder`` or a folder
    inside it (``None``: never); the paths renamed into place, relative to ``folder``
    (``"best.pt"``, ``"data/round-001/manifest.json"``), are appended to ``writes``."""
    real = os.replace
    count = [0]

    def replace(src, dst, *args, **kwargs):
        target = Path(dst).resolve()
        if folder.resolve() in target.parents:
            if count[0] == k:
                raise Killed(f"killed after write {k}")
            count[0] += 1
            if writes is not None:
                writes.append(target.relative_to(folder.resolve()).as_posix())
        return real(src, dst, *args, **kwargs)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(os, "replace", replace)
        yield


def _csv(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(path.read_text()))) if path.is_file() else []


def _tensors_equal(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def _best_window(writes: list[str], k: int) -> bool:
    """Whether a kill after write ``k`` falls between a new ``best.pt`` and its record
    (``progress.json``), where a load of ``best.pt`` is refused."""
    return writes[k - 1] == "best.pt" or writes[k - 2 : k] == ["best.pt", "checksums.json"]


def _check_consistent(out: Path, point: str, weights_at, refusable: bool) -> None:
    """The folder describes the checkpoint it holds: every log's rows are at or before
    ``last.pt``'s point, and ``best.pt`` is the one ``progress.json`` names (or, only
    when the kill came right after ``best.pt`` was written, it is refused)."""
    if not (out / "last.pt").is_file():
        return
    last = torch.load(out / "last.pt", weights_only=True)
    at = last[point]
    for log in out.glob("*.csv"):
        rows = _csv(log)
        column = "timesteps" if "timesteps" in (rows[0] if rows else {}) else "epoch"
        assert all(float(r[column]) <= at for r in rows), (log.name, at)
    progress = out / "progress.json"
    if not (out / "best.pt").is_file() or not progress.is_file():
        return
    record = json.loads(progress.read_text())
    try:
        net = load_network(out)
    except CheckpointError as error:
        assert refusable, f"refused outside the best.pt window: {error}"
        assert "progress.json" in str(error) and "resume" in str(error)
        return
    assert record["best_sha256"] == sha256_file(out / "best.pt")
    assert _tensors_equal(net.state_dict(), weights_at(record))


# --------------------------------------------------------------------------- fine-tuning
TINY_FT = FinetuneConfig(
    timesteps=32,
    n_envs=1,
    n_steps=32,
    batch_size=16,
    n_epochs=1,
    critic_warmup=0,
    env_overrides={"n_robots": 3, "n_obstacles": 4, "max_cycles": 30},
    eval_every=32,
    eval_maps=1,
    safety=False,
)


@pytest.fixture
def ft_patched(monkeypatch):
    """Every validation is a new best (so best.pt is replaced), no TensorBoard (speed),
    one torch thread; returns the actor validated at each step."""
    monkeypatch.setattr(rl_validation, "_score", lambda row: (row["timesteps"],))
    monkeypatch.setattr("mrpp_agents.runs.rundir.RunDir.tensorboard_dir", lambda self: None)
    actors: dict[int, dict] = {}
    export = rl_validation.export_policy_net

    def spy(policy):
        net = export(policy)
        actors.setdefault(len(actors), {k: v.clone() for k, v in net.state_dict().items()})
        return net

    monkeypatch.setattr(rl_validation, "export_policy_net", spy)
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield actors
    torch.set_num_threads(previous)


def _ft_weights(actors):
    return lambda record: actors[record["best"]["timesteps"] // TINY_FT.eval_every]


def _ft_final(out: Path) -> dict:
    def no_seconds(rows):
        return [{k: v for k, v in r.items() if k != "seconds"} for r in rows]

    progress = json.loads((out / "progress.json").read_text())
    progress["evaluations"] = no_seconds(progress["evaluations"])
    progress["best"] = no_seconds([progress["best"]])[0]
    return {
        "best": torch.load(out / "best.pt", weights_only=True),
        "last": torch.load(out / "last.pt", weights_only=True)["policy"],
        "eval": no_seconds(_csv(out / "eval.csv")),
        "episodes": (out / "episodes.csv").read_text(),
        "progress": progress,
    }


def _same_final(a: dict, b: dict) -> bool:
    return (
        _tensors_equal(a["best"], b["best"])
        and _tensors_equal(a["last"], b["last"])
        and {k: a[k] for k in ("eval", "episodes", "progress")}
        == {k: b[k] for k in ("eval", "episodes", "progress")}
    )


def test_finetune_killed_right_after_a_new_best_never_loads_an_undescribed_best(
    tmp_path, ft_patched
) -> None:
    """The finding: a kill just after the new best.pt (step 32) was written left best.pt
    holding the step-32 actor while progress.json said step 0 was best, and loading
    the folder returned it."""
    out = tmp_path / "ft"
    real, seen = os.replace, []

    def replace(src, dst, *args, **kwargs):
        if len(seen) == 2:  # best.pt of step 0, then of step 32, is in place: kill
            raise Killed
        real(src, dst, *args, **kwargs)
        if Path(dst).name == "best.pt":
            seen.append(dst)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(os, "replace", replace)
        with pytest.raises(Killed):
            finetune(INIT, out, TINY_FT, progress=False)
    record = json.loads((out / "progress.json").read_text())
    try:
        net = load_network(out)
    except CheckpointError as error:
        assert "not the checkpoint" in str(error) and "progress.json" in str(error)
    else:
        assert _tensors_equal(net.state_dict(), _ft_weights(ft_patched)(record)), (
            f"best.pt is not the step-{record['best']['timesteps']} actor progress.json names"
        )
    finetune(INIT, out, resume=True, progress=False)  # the resume repairs the folder
    record = json.loads((out / "progress.json").read_text())
    assert record["best"]["timesteps"] == 32
    assert _tensors_equal(load_network(out).state_dict(), ft_patched[1])


def test_finetune_resume_drops_the_episodes_of_the_discarded_segment(tmp_path, ft_patched):
    """The finding: after a kill in the step-32 validation (last.pt still at step 0)
    and a resume, episodes.csv kept the rows of the discarded first rollout."""
    out = tmp_path / "ft"
    validate = rl_validation._Run.validate
    calls = []

    def validate_then_die(run, model):
        calls.append(model.num_timesteps)
        if len(calls) == 2:
            raise Killed
        return validate(run, model)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(rl_validation._Run, "validate", validate_then_die)
        with pytest.raises(Killed):
            finetune(INIT, out, TINY_FT, progress=False)
    assert torch.load(out / "last.pt", weights_only=True)["num_timesteps"] == 0
    finetune(INIT, out, resume=True, progress=False)
    rows = _csv(out / "episodes.csv")
    assert rows, "the resumed rollout finished no episode"
    stale = [r for r in rows if r["resumed"] == "0" and int(r["timesteps"]) > 0]
    assert not stale, f"{len(stale)} rows of the discarded segment past the resume point"


def test_finetune_killed_after_any_write_resumes_to_the_same_run(tmp_path, ft_patched) -> None:
    """Kill after write k (the start, step 0's last.pt, every write of the step-32
    commit that replaces best.pt, the final progress.json): the folder is consistent,
    and resuming it gives exactly what resuming the same last.pt gives anywhere else
    (and, from the finished last.pt or a fresh start, the uninterrupted run)."""
    reference, writes = tmp_path / "reference", []
    with kill_after(reference, None, writes):
        finetune(INIT, reference, TINY_FT, progress=False)
    actors = dict(ft_patched)
    final = _ft_final(reference)
    best_writes = [i for i, name in enumerate(writes) if name == "best.pt"]
    cycle = range(best_writes[1] - 6, len(writes))  # last.pt x3, eval, episodes, best x3, json
    points = sorted({3, 4, *cycle})
    groups: dict[str | None, dict] = {None: final, sha256_file(reference / "last.pt"): final}
    for k in points:
        out = tmp_path / f"k{k}"
        with kill_after(out, k), pytest.raises(Killed):
            finetune(INIT, out, TINY_FT, progress=False)
        window = _best_window(writes, k)
        _check_consistent(out, "num_timesteps", _ft_weights(actors), refusable=window)
        key = sha256_file(out / "last.pt") if (out / "config.json").is_file() else None
        finetune(INIT, out, TINY_FT, resume=key is not None, progress=False)
        got = _ft_final(out)
        assert _same_final(groups.setdefault(key, got), got), f"killed after write {k}"


# --------------------------------------------------------------------------- BC
@pytest.fixture(scope="module")
def bc_data(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("data")
    config = mrpp_env.EnvConfig(n_robots=5, n_obstacles=10)
    generate_dataset("simple-grid", 24, root, base_config=config, snapshots_per_shard=8,
                     progress=False)  # fmt: skip
    return root


def _bc_final(out: Path) -> dict:
    rows = [{k: v for k, v in r.items() if k != "seconds"} for r in _csv(out / "metrics.csv")]
    return {
        "best": torch.load(out / "best.pt", weights_only=True),
        "last": torch.load(out / "last.pt", weights_only=True)["model"],
        "metrics": rows,
        "progress": json.loads((out / "progress.json").read_text()),
        "test": json.loads((out / "test_metrics.json").read_text()),
    }


def test_bc_killed_after_any_write_resumes_to_the_uninterrupted_run(
    bc_data, tmp_path, monkeypatch
) -> None:
    monkeypatch.setattr("mrpp_agents.runs.rundir.RunDir.tensorboard_dir", lambda self: None)
    cfg = TrainConfig(epochs=2, iterations=2, batch_size=4, seed=0, threads=1)
    reference, writes = tmp_path / "reference", []
    epoch_weights: dict[int, dict] = {}
    with kill_after(reference, None, writes):
        train("graphsage", bc_data, reference, hops=1, config=cfg, progress=False)
    final = _bc_final(reference)
    # the weights of each epoch: the last.pt of a run stopped there
    for epochs in (1, 2):
        out = tmp_path / f"epochs{epochs}"
        short = dataclasses.replace(cfg, epochs=epochs)
        train("graphsage", bc_data, out, hops=1, config=short, progress=False)
        epoch_weights[epochs] = torch.load(out / "last.pt", weights_only=True)["model"]

    def weights_at(record):
        return epoch_weights[record["best_epoch"]]

    for k in range(len(writes)):
        out = tmp_path / f"k{k}"
        with kill_after(out, k), pytest.raises(Killed):
            train("graphsage", bc_data, out, hops=1, config=cfg, progress=False)
        _check_consistent(out, "epoch", weights_at, refusable=_best_window(writes, k))
        resume = (out / "config.json").is_file()
        train("graphsage", bc_data, out, hops=1, config=cfg, resume=resume, progress=False)
        got = _bc_final(out)
        assert _tensors_equal(got.pop("best"), final["best"]), k
        assert _tensors_equal(got.pop("last"), final["last"]), k
        assert got == {k: v for k, v in final.items() if k not in ("best", "last")}, k


# --------------------------------------------------------------------------- DAgger
DAGGER_ENV = mrpp_env.EnvConfig(n_robots=4, n_obstacles=8, max_cycles=12)
TINY_DAGGER = DaggerConfig(
    rounds=2, episodes_per_round=3, steps_per_round=2, batch_size=4, val_maps=1
)  # 3 episodes: 2 shards per round (EPISODES_PER_SHARD = 2), so a kill can fall between


@pytest.fixture(scope="module")
def dagger_init(tmp_path_factory) -> tuple[Path, Path]:
    """An expert data set and a tiny BC run on it (DAgger's data and init)."""
    root = tmp_path_factory.mktemp("dagger")
    generate_dataset("simple-grid", 20, root / "data", base_config=DAGGER_ENV,
                     snapshots_per_shard=8, progress=False)  # fmt: skip
    cfg = TrainConfig(epochs=1, iterations=3, batch_size=4, seed=0)
    train("cnn", root / "data", root / "bc", hops=2, config=cfg, progress=False)
    return root / "data", root / "bc"


def _files(folder: Path) -> dict[str, str]:
    """SHA-256 of every file under ``folder`` but temporary ones (relative path → hex)."""
    return {
        p.relative_to(folder).as_posix(): sha256_file(p)
        for p in sorted(folder.rglob("*"))
        if p.is_file() and not p.name.startswith(".")
    }


def _dagger_final(out: Path) -> dict:
    """What a finished DAgger run holds, timings and resume records left out."""

    def no_seconds(row):
        return {k: v for k, v in row.items() if k != "seconds"}

    progress = json.loads((out / "progress.json").read_text())
    progress["rows"] = [no_seconds(r) for r in progress["rows"]]
    progress["best"] = no_seconds(progress["best"])
    last = torch.load(out / "last.pt", weights_only=True)
    config = json.loads((out / "config.json").read_text())
    config.pop("resumes", None)
    files = _files(out)
    return {
        "rounds": [no_seconds(r) for r in _csv(out / "rounds.csv")],
        "progress": progress,
        "best": state_sha256(torch.load(out / "best.pt", weights_only=True)),
        "last": (last["round"], state_sha256(last["model"]), last["round_files"]),
        "config": config,
        "names": sorted(name for name in files if name != "config.json"),
        "data": {name: digest for name, digest in files.items() if name.startswith("data/")},
    }


def _check_dagger_folder(out: Path, reference: Path, weights: dict, refusable: bool) -> None:
    """A killed DAgger run's folder describes its ``last.pt`` (round ``done``): the logs
    are at or before it, ``best.pt`` is the one ``progress.json`` names (or refused,
    only between the two writes), rounds ``1..done`` are complete and the reference's
    (the manifest SHA-256 ``last.pt`` recorded), a later round folder is at most the
    one being collected."""
    if not (out / "config.json").is_file():  # killed in the start: not a run yet
        assert not {"rounds.csv", "progress.json", "best.pt", "data"} & set(os.listdir(out))
        return
    last = load_checkpoint(out, "last.pt")  # checksum-verified
    done, rows = last["round"], last["rows"]
    logged = _csv(out / "rounds.csv")
    assert len(logged) <= len(rows), (len(logged), done)
    for row, stored in zip(logged, rows):
        assert row == {c: str(stored[c]) for c in dagger_run.ROUND_COLUMNS}
    if not (out / "progress.json").is_file():  # killed before the start's views
        assert not logged and not (out / "best.pt").is_file()
        return
    progress = json.loads((out / "progress.json").read_text())
    assert not progress["finished"] and progress["rounds_done"] <= done
    recorded = [r["round"] for r in progress["rows"]]
    assert recorded == [r["round"] for r in rows][: len(recorded)]
    if (out / "best.pt").is_file():
        try:
            net = load_network(out, "best.pt")
        except CheckpointError as error:
            assert refusable, f"refused outside the best.pt window: {error}"
            assert "progress.json" in str(error) and "resume" in str(error)
        else:
            assert progress["best_sha256"] == sha256_file(out / "best.pt")
            assert _tensors_equal(net.state_dict(), weights[progress["best"]["round"]])
    assert len(last["round_files"]) == done
    for k in range(1, done + 1):
        folder = round_folder(out, k)
        assert _files(folder) == _files(round_folder(reference, k)), k
        assert (
            sha256_file(folder / "manifest.json") == last["round_files"][k - 1]["manifest_sha256"]
        )
    later = sorted(p.name for p in (out / "data").glob("round-*") if int(p.name[6:]) > done)
    assert later in ([], [round_folder(out, done + 1).name]), later


COMMIT = ["checksums.json", "last.pt", "checksums.json", "rounds.csv",
          "checksums.json", "best.pt", "checksums.json", "progress.json"]  # fmt: skip
"""The writes of a DAgger round's commit that is a new best (:meth:`RunDir.commit`:
``last.pt`` with its pending and final checksum, ``rounds.csv``, ``best.pt``, its
record)."""


def _dagger_points(writes: list[str]) -> dict[int, str]:
    """The kill points of the DAgger test (k: kill instead of write k, i.e. after
    writes ``0..k-1``) and what each leaves. Left out, as repeats of a covered state:
    the start before ``last.pt`` is whole (like k = config.json's), the round-0 commit
    before its ``best.pt`` (as round 1's), round 2's commit (as round 1's), the
    collection's other shard boundaries."""
    start = writes.index("config.json")
    first_best = writes.index("best.pt")
    shard = writes.index("data/round-001/train-00000.shard")
    commit = len(writes) - writes[::-1].index("data/round-001/manifest.json")
    assert writes[commit : commit + len(COMMIT)] == COMMIT, writes
    points = {
        start: "last.pt of the start, no config.json: not a run (a fresh start)",
        start + 1: "config.json, no rounds.csv / progress.json yet",
        first_best + 1: "the first best.pt (round 0), its checksum pending",
        first_best + 2: "the first best.pt, progress.json written before it (null)",
        shard + 1: "round 1 collecting: one shard of two, manifest incomplete",
        writes.index("data/round-002/train-00000.shard") + 1: "round 2 collecting",
        len(writes) - 2: "every round committed, the final views not written",
    }
    for i, name in enumerate(COMMIT):
        points[commit + i] = f"round 1 collected, its commit stopped before {name}"
    points[commit + len(COMMIT)] = "round 1 committed, round 2 not started"
    return dict(sorted(points.items()))


def test_dagger_killed_after_any_write_resumes_to_the_uninterrupted_run(
    dagger_init, tmp_path, monkeypatch
) -> None:
    """Kill after write k (:func:`_dagger_points`, every write of round 1's commit
    among them): the folder describes its last.pt, and the resume (a fresh start when
    the kill came before config.json) finishes the uninterrupted run: the same
    rounds.csv, progress.json, best.pt, last.pt and round folders.

    The finding: killed right after the first best.pt (round 0), the folder held a
    best.pt while its progress.json (written at the start) said there was none, and
    load_network loaded it."""
    data, bc = dagger_init
    monkeypatch.setattr("mrpp_agents.runs.rundir.RunDir.tensorboard_dir", lambda self: None)
    monkeypatch.setattr(dagger_run, "_score", lambda row: (row["round"],))  # all new bests
    weights: dict[int, dict] = {}  # round -> the network after it
    finish = dagger_run._Loop._finish_round

    def spy(loop, row):
        finish(loop, row)
        weights.setdefault(loop.done, {k: v.clone() for k, v in loop.net.state_dict().items()})

    monkeypatch.setattr(dagger_run._Loop, "_finish_round", spy)
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        reference, writes = tmp_path / "reference", []
        with kill_after(reference, None, writes):
            dagger(bc, data, reference, TINY_DAGGER, progress=False)
        final = _dagger_final(reference)
        for k, what in _dagger_points(writes).items():
            out = tmp_path / f"k{k}"
            with kill_after(out, k), pytest.raises(Killed):
                dagger(bc, data, out, TINY_DAGGER, progress=False)
            _check_dagger_folder(out, reference, weights, _best_window(writes, k))
            if (out / "config.json").is_file():
                dagger(bc, data, out, resume=True, progress=False)
            else:
                dagger(bc, data, out, TINY_DAGGER, progress=False)
            assert _dagger_final(out) == final, f"killed after write {k}: {what}"
    finally:
        torch.set_num_threads(previous)
