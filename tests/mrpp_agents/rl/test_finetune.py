"""``finetune()``: run directories, determinism, critic warm-up, resume, progress, the
README example and fixed bugs."""

from __future__ import annotations

import csv
import functools
import importlib
import io
import json
import runpy
import shutil
import sys
import time

import pytest
import torch
from rl_support import (
    E2E,
    INIT,
    ROOT,
    TINY_ENV,
    _final_net_state,
    _final_policy_state,
    _last,
    _no_seconds,
    _states_equal,
    _tiny,
)

import mrpp_env
from mrpp_agents.cli import main
from mrpp_agents.evaluation.worlds import evaluation_layouts, run_on_layouts
from mrpp_agents.policies.protocol import ExpertPolicy, TorchPolicy
from mrpp_agents.policies.registry import load_policy
from mrpp_agents.policies.safety import SafeSequentialPolicy
from mrpp_agents.rl import (
    FinetuneConfig,
    finetune,
)
from mrpp_agents.runs.rundir import ResumeError
from mrpp_env.metrics import summarize

# the module, not the function `mrpp_agents.rl.finetune` that shadows it in the package
finetune_module = importlib.import_module("mrpp_agents.rl.finetune")


def test_finetune_writes_a_run_directory(e2e_run, bc_net) -> None:
    out, config, result = e2e_run
    assert result["out"] == str(out) and result["timesteps"] == 128
    rows = result["evaluations"]
    assert [r["timesteps"] for r in rows] == [0, 64, 128]
    assert result["baseline"] == rows[0] and result["final"] == rows[-1]
    assert result["best"] in rows and rows[0]["best"] is True
    for row in rows:
        assert 0.0 <= row["success_rate_ci_low"] <= row["success_rate"] <= 1.0
        assert row["success_rate"] <= row["success_rate_ci_high"] <= 1.0
    for name in (
        "config.json",
        "best.pt",
        "last.pt",
        "checksums.json",
        "eval.csv",
        "progress.json",
    ):
        assert (out / name).is_file(), name

    stored = json.loads((out / "config.json").read_text())
    assert stored["format"] == "mrpp-geognn-run-v1"
    assert stored["model"] == bc_net.config()
    assert stored["training"]["init"] == INIT
    assert FinetuneConfig.from_json(stored["training"]["finetune"]) == config

    progress = json.loads((out / "progress.json").read_text())
    assert progress["finished"] is True and progress["timesteps"] == 128
    assert progress["evaluations"] == rows and progress["best"] == result["best"]
    with (out / "eval.csv").open() as f:
        table = list(csv.DictReader(f))
    assert [int(r["timesteps"]) for r in table] == [0, 64, 128]
    assert [float(r["success_rate"]) for r in table] == [r["success_rate"] for r in rows]

    assert _last(out)["num_timesteps"] == 128 and not (out / "ppo_last.zip").exists()
    policy = load_policy(out)
    assert isinstance(policy, TorchPolicy)
    best = torch.load(out / "best.pt", weights_only=True)
    assert list(best) == list(bc_net.state_dict())
    for key, value in policy.net.state_dict().items():
        assert torch.equal(value, best[key]), key


def test_baseline_row_is_the_bc_policy(e2e_run, bc_net) -> None:
    _, config, result = e2e_run
    env_config = config.env_config()
    layouts = evaluation_layouts(env_config, config.eval_maps, config.eval_seed)
    records = run_on_layouts(
        SafeSequentialPolicy(TorchPolicy(bc_net), env_config), env_config, layouts
    )
    summary = summarize(records, seed=config.eval_seed)
    unsafe = summarize(
        run_on_layouts(TorchPolicy(bc_net), env_config, layouts), seed=config.eval_seed
    )
    assert unsafe["success_rate"]["value"] != summary["success_rate"]["value"]  # it matters
    baseline = result["baseline"]
    assert baseline["timesteps"] == 0
    for name in ("success_rate", "flowtime_increase_success", "makespan"):
        assert baseline[name] == summary[name]["value"], name
        assert baseline[f"{name}_ci_low"] == summary[name]["ci_low"], name
        assert baseline[f"{name}_ci_high"] == summary[name]["ci_high"], name


def test_mrpp_evaluate_loads_the_run(e2e_run, tmp_path, monkeypatch, capsys) -> None:
    out, _, _ = e2e_run
    # `mrpp evaluate` has no team-size flags: shrink its default world (15 robots, 30
    # obstacles) so one map takes a second, not twenty
    small = functools.partial(mrpp_env.EnvConfig, **TINY_ENV)
    monkeypatch.setattr(mrpp_env, "EnvConfig", small)
    report = tmp_path / "ev"
    code = main(["evaluate", "--policy", str(out), "--maps", "1", "--out", str(report)])
    assert code == 0
    assert "success_rate" in capsys.readouterr().out
    evaluation = json.loads((report / "evaluation.json").read_text())
    assert evaluation["policy"] == str(out) and evaluation["maps"] == 1
    assert len(evaluation["per_map"][0]["reached"]) == TINY_ENV["n_robots"]


# The tiny runs: one rollout of 32 steps of one team.
def test_same_seed_same_run_other_seed_other_run(runs) -> None:
    a, b, c = runs["seed0"], runs["seed0-again"], runs["seed1"]
    best_a = torch.load(a / "best.pt", weights_only=True)
    best_b = torch.load(b / "best.pt", weights_only=True)
    assert all(torch.equal(best_a[k], best_b[k]) for k in best_a)
    rows_a = json.loads((a / "progress.json").read_text())["evaluations"]
    rows_b = json.loads((b / "progress.json").read_text())["evaluations"]
    assert _no_seconds(rows_a) == _no_seconds(rows_b)
    final_a, final_b, final_c = (_final_policy_state(p) for p in (a, b, c))
    assert list(final_a) == list(final_b)
    for key in final_a:
        assert torch.equal(final_a[key], final_b[key]), key
    assert not all(torch.equal(final_a[k], final_c[k]) for k in final_a)


def test_freeze_encoder(runs, bc_state) -> None:
    frozen = _final_net_state(runs["frozen-encoder"])
    assert _states_equal(frozen, bc_state, "encoder.")  # weights and BatchNorm statistics
    assert not _states_equal(frozen, bc_state, "layers.")
    assert not _states_equal(frozen, bc_state, "mapper.")

    trained = _final_net_state(runs["seed0"])  # the default trains the encoder too
    assert not _states_equal(trained, bc_state, "encoder.")
    buffers = [k for k in bc_state if "running_" in k or "num_batches" in k]
    assert buffers and all(torch.equal(trained[k], bc_state[k]) for k in buffers)


def test_critic_warmup_trains_only_the_critic(warmup_run, bc_state) -> None:
    out, initial = warmup_run
    final = _final_policy_state(out)
    assert _states_equal(final, initial, "features_extractor.")
    assert _states_equal(final, initial, "mlp_extractor.mapper.")
    # the critic that learns: RobotPPO's per-robot critic, or the team critic of plain PPO
    if any(k.startswith("robot_critic.") for k in final):
        assert not _states_equal(final, initial, "robot_critic.")
    else:
        assert not _states_equal(final, initial, "mlp_extractor.critic.")
        assert not _states_equal(final, initial, "value_net.")
    actor = _final_net_state(out)
    assert all(torch.equal(actor[k], v) for k, v in bc_state.items())


def test_resume_continues_the_run(warmup_run, tmp_path, bc_state, capsys) -> None:
    out = tmp_path / "ft"
    shutil.copytree(warmup_run[0], out)
    before = json.loads((out / "progress.json").read_text())["evaluations"]

    result = finetune(INIT, out, None, resume=True, timesteps=64, progress=False)
    assert result["timesteps"] == 64
    rows = result["evaluations"]
    assert [r["timesteps"] for r in rows] == [0, 32, 64]
    assert rows[:2] == before
    assert result["final"]["timesteps"] == 64
    stored = json.loads((out / "config.json").read_text())["training"]["finetune"]
    assert stored["timesteps"] == 64
    progress = json.loads((out / "progress.json").read_text())
    assert progress["finished"] is True and progress["timesteps"] == 64
    with (out / "eval.csv").open() as f:
        assert [int(r["timesteps"]) for r in csv.DictReader(f)] == [0, 32, 64]
    # the warm-up is over: the second rollout trains the actor
    actor = _final_net_state(out)
    assert not all(torch.equal(actor[k], v) for k, v in bc_state.items())

    capsys.readouterr()
    code = main(["finetune", "--init", INIT, "--out", str(out), "--resume", "--timesteps", "96"])
    assert code == 0
    text = capsys.readouterr().out  # a "validation @ 96 steps" line, then the JSON summary
    printed = json.loads(text[text.index("{") :])
    assert printed["timesteps"] == 96 and printed["final"]["timesteps"] == 96
    progress = json.loads((out / "progress.json").read_text())
    assert progress["timesteps"] == 96 and progress["finished"] is True
    assert [r["timesteps"] for r in progress["evaluations"]] == [0, 32, 64, 96]
    assert _last(out)["num_timesteps"] == 96


def test_resume_is_reproducible(warmup_run, tmp_path) -> None:
    """Two resumes of the same checkpoint (one passing the stored config) agree exactly."""
    outs = [tmp_path / "a", tmp_path / "b"]
    for out in outs:
        shutil.copytree(warmup_run[0], out)
    first = finetune(INIT, outs[0], None, resume=True, timesteps=64, progress=False)
    stored = _tiny(critic_warmup=1)
    second = finetune(INIT, outs[1], stored, resume=True, timesteps=64, progress=False)
    assert _no_seconds(first["evaluations"]) == _no_seconds(second["evaluations"])
    state_a, state_b = (_final_policy_state(out) for out in outs)
    assert all(torch.equal(state_a[k], state_b[k]) for k in state_a)


def test_finetune_refuses_to_overwrite_or_resume_nothing(e2e_run, tmp_path, capsys) -> None:
    existing = tmp_path / "existing"
    existing.mkdir()
    shutil.copy(e2e_run[0] / "config.json", existing / "config.json")
    config_text = (existing / "config.json").read_text()
    with pytest.raises(ValueError, match="already holds a run"):
        finetune(INIT, existing, _tiny(), progress=False)
    assert (existing / "config.json").read_text() == config_text
    assert sorted(p.name for p in existing.iterdir()) == ["config.json"]

    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match="nothing to resume"):
        finetune(INIT, empty, resume=True, progress=False)
    with pytest.raises(ValueError, match="nothing to resume"):
        finetune(INIT, tmp_path / "missing", resume=True, progress=False)
    with pytest.raises(ValueError, match="init"):
        finetune(tmp_path / "no-such-run", tmp_path / "x", _tiny(), progress=False)

    capsys.readouterr()
    assert main(["finetune", "--init", INIT, "--out", str(existing), "--timesteps", "32"]) == 2
    assert "already holds a run" in capsys.readouterr().err


def test_resume_with_a_different_config_is_refused(e2e_run, tmp_path) -> None:
    """A resume refuses what it cannot honour, naming the setting and both values, and
    leaves config.json as it was (the reporter's ``--resume --lr 0.5``)."""
    out = tmp_path / "ft"
    shutil.copytree(e2e_run[0], out)
    before = (out / "config.json").read_text()
    message = r"cannot change learning_rate \(stored 0.0002, given 0.5\)"
    with pytest.raises(ResumeError, match=message):
        finetune(INIT, out, _tiny(**{**E2E, "learning_rate": 0.5}), resume=True, progress=False)
    with pytest.raises(ResumeError, match=message):
        finetune(INIT, out, {"learning_rate": 0.5}, resume=True, timesteps=192, progress=False)
    with pytest.raises(ResumeError, match="no field"):
        finetune(INIT, out, {"lr": 0.5}, resume=True, progress=False)
    with pytest.raises(ResumeError, match="another network"):
        finetune("cnn-pretrained", out, resume=True, progress=False)
    assert (out / "config.json").read_text() == before


def test_resume_records_what_it_changed(e2e_run, tmp_path) -> None:
    """The honoured change (a new timesteps total, as a mapping: what a CLI passes for
    the flags given) is applied and recorded in config.json's "resumes"."""
    out = tmp_path / "ft"
    shutil.copytree(e2e_run[0], out)
    result = finetune(INIT, out, {"timesteps": 192}, resume=True, progress=False)
    assert result["timesteps"] == 192
    stored = json.loads((out / "config.json").read_text())
    assert stored["training"]["finetune"]["timesteps"] == 192
    assert stored["training"]["finetune"]["learning_rate"] == E2E.get("learning_rate", 2e-4)
    assert stored["resumes"] == [{"at": {"timesteps": 128}, "changed": {"timesteps": [128, 192]}}]
    finetune(INIT, out, None, resume=True, progress=False)  # nothing to do, nothing changed
    stored = json.loads((out / "config.json").read_text())
    assert stored["resumes"][-1] == {"at": {"timesteps": 192}, "changed": {}}


# --------------------------------------------------------------------------- progress
def test_the_training_bar_leaves_validation_out_of_its_rate() -> None:
    bar = finetune_module._TrainingBar(1000, 0, True, file=io.StringIO(), mininterval=0)
    bar.update(10)
    with bar.paused():
        time.sleep(1.0)  # a validation
    bar.update(10)
    stats = bar.bar.format_dict
    bar.close()
    assert stats["elapsed"] < 0.5
    assert stats["rate"] > 100  # 20 steps in well under a second, not 20 per second


def test_validation_progress_moves_every_team_step() -> None:
    class Bar:
        def __init__(self) -> None:
            self.updates: list[int] = []
            self.postfix = ""

        def update(self, n: int) -> None:
            self.updates.append(n)

        def set_postfix_str(self, text: str, refresh: bool = True) -> None:
            self.postfix = text

    config = mrpp_env.EnvConfig(**TINY_ENV)
    layouts = evaluation_layouts(config, 2, seed=1)
    bar = Bar()
    ticking = finetune_module._Ticking(ExpertPolicy(), bar, config.max_cycles, len(layouts))
    records = run_on_layouts(ticking, config, layouts)
    ticking.close()
    plain = run_on_layouts(ExpertPolicy(), config, layouts)
    assert [r.steps for r in records] == [r.steps for r in plain]
    assert [r.path_length.tolist() for r in records] == [r.path_length.tolist() for r in plain]
    assert bar.updates.count(1) >= sum(r.steps for r in records)
    assert sum(bar.updates) == len(layouts) * config.max_cycles
    assert bar.postfix == "map 2/2"


def test_finetune_shows_validation_progress(tmp_path, capsys) -> None:
    finetune(INIT, tmp_path / "ft", _tiny(), progress=True)
    err = capsys.readouterr().err
    assert "validate @ 0" in err and "map 1/1" in err and "finetune" in err


# --------------------------------------------------------------------------- the example
def test_finetune_example_runs(tmp_path, monkeypatch, capsys) -> None:
    out = tmp_path / "example"
    argv = ["--timesteps", "32", "--robots", "3", "--obstacles", "4", "--eval-maps", "1"]
    argv += ["--n-envs", "1", "--n-steps", "32", "--out", str(out)]
    monkeypatch.setattr(sys, "argv", ["finetune_ppo.py", *argv])
    runpy.run_path(str(ROOT / "examples" / "finetune_ppo.py"), run_name="__main__")
    text = capsys.readouterr().out
    assert "BC" in text and "fine-tuned" in text and "success" in text
    assert (out / "best.pt").is_file() and (out / "last.pt").is_file()


# --------------------------------------------------------------------------- known bugs
def test_a_start_interrupted_in_its_first_validation_can_be_resumed(tmp_path, monkeypatch) -> None:
    """The model is saved before the first (slow) validation: a start that is
    interrupted there leaves a resumable run, not a stuck directory."""
    out = tmp_path / "ft"

    def crash(run, model):
        raise KeyboardInterrupt  # e.g. Ctrl-C during the first validation

    with monkeypatch.context() as patch:
        patch.setattr(finetune_module._Run, "validate", crash)
        with pytest.raises(KeyboardInterrupt):
            finetune(INIT, out, _tiny(), progress=False)
    assert (out / "last.pt").is_file()
    with pytest.raises(ValueError, match="already holds a run"):
        finetune(INIT, out, _tiny(), progress=False)
    result = finetune(INIT, out, resume=True, progress=False)
    assert result["timesteps"] == 32
    assert [row["timesteps"] for row in result["evaluations"]][0] == 0


def test_a_config_that_cannot_build_leaves_no_run(tmp_path) -> None:
    out = tmp_path / "ft"
    bad = _tiny(env_overrides={**TINY_ENV, "local_map_size": 20})  # BC net wants 40
    with pytest.raises(ValueError, match="map_size"):
        finetune(INIT, out, bad, progress=False)
    assert not (out / "config.json").exists()
    assert finetune(INIT, out, _tiny(), progress=False)["timesteps"] == 32


def test_resume_keeps_tuple_valued_env_overrides(tmp_path) -> None:
    """config.json stores env_overrides as JSON (tuples become lists); a tuple field such
    as obstacle_lengths must still resume."""
    config = _tiny(env_overrides={**TINY_ENV, "obstacle_lengths": (1.0, 2.0)})
    out = tmp_path / "ft"
    finetune(INIT, out, config, progress=False)
    result = finetune(INIT, out, resume=True, timesteps=64, progress=False)
    assert result["timesteps"] == 64


@pytest.mark.parametrize(
    "flags, named",
    [(["--timesteps", "0"], "timesteps"), (["--batch-size", "1"], "batch_size")],
)
def test_cli_finetune_rejects_bad_budgets(flags, named, tmp_path, monkeypatch, capsys) -> None:
    """``--timesteps 0`` is an error (not the default 20000); so is ``--batch-size 1``."""
    calls = []

    def fake_finetune(init, out, config, resume=False, timesteps=None):
        calls.append(config)  # never train here, whatever the CLI passes
        return {"out": str(out), "timesteps": 0, "baseline": None, "best": None, "final": None}

    monkeypatch.setattr(finetune_module, "finetune", fake_finetune)
    code = main(["finetune", "--init", INIT, "--out", str(tmp_path / "ft"), *flags])
    assert (code, calls) == (2, [])
    assert named in capsys.readouterr().err


def test_resuming_a_finished_run_is_a_no_op(warmup_run, tmp_path) -> None:
    """Running the same ``--resume`` again after the run finished changes nothing (a
    loaded PPO model has no logger before it learns)."""
    out = tmp_path / "ft"
    shutil.copytree(warmup_run[0], out)
    before = json.loads((out / "progress.json").read_text())
    result = finetune(INIT, out, resume=True, progress=False)
    assert result["timesteps"] == 32
    assert result["evaluations"] == before["evaluations"]
    assert main(["finetune", "--init", INIT, "--out", str(out), "--resume"]) == 0


@pytest.mark.parametrize("threads", [1, 0])
def test_the_run_uses_its_torch_threads_and_restores_them(monkeypatch, tmp_path, threads):
    seen = []
    monkeypatch.setattr(finetune_module, "_learn", lambda *a: seen.append(torch.get_num_threads()))
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        finetune(INIT, tmp_path / "ft", _tiny(threads=threads), progress=False)
        assert seen == [1 if threads else 2]  # 0 leaves torch's setting
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_threads_is_a_checked_recorded_field() -> None:
    with pytest.raises(ValueError, match="FinetuneConfig.threads"):
        FinetuneConfig(threads=-1)
    assert FinetuneConfig().threads == 1
    old = FinetuneConfig().to_json()
    del old["threads"]
    assert FinetuneConfig.from_json(old).threads == 0  # what runs before the field used
