"""The speed measurements as library code: figures, targets, reports, the env benchmark
(no torch), and the data / policy benchmarks' figures and exit status."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from mrpp_agents.bench.speed.env_measure import EnvSpeedSettings, env_figures, measure_env
from mrpp_agents.bench.speed.report import Figure, SpeedReport, Target, format_value


def test_targets_and_figures() -> None:
    assert Target(">=", 100.0).met(100.0) and not Target(">=", 100.0).met(99.9)
    assert Target("<", 5.0).met(4.0) and not Target("<", 5.0).met(5.0)
    assert not Target("<=", 5.0).met(float("nan"))
    with pytest.raises(ValueError, match=r"Target\.op must be one of"):
        Target("=>", 1.0)
    with pytest.raises(ValueError, match=r"Target\.bound must be a number, got '1'"):
        Target(">=", "1")  # type: ignore[arg-type]
    f = Figure("gen", "snapshots/s", 50.0, Target(">=", 100.0))
    assert f.met is False and Figure("x", "ms", 1.0).met is None
    assert Figure.from_json(json.loads(json.dumps(f.to_json()))) == f
    assert "NOT MET" in f.describe()
    assert [format_value(v) for v in (1709.8, 714857.0, 0.097983, 48.9799, float("nan"))] == [
        "1,710", "714,857", "0.09798", "48.98", "—",
    ]  # fmt: skip


def test_report_targets_met_and_round_trip() -> None:
    figures = (
        Figure("a", "x/s", 10.0, Target(">=", 5.0)),
        Figure("b", "ms", 9.0, Target("<=", 5.0)),
        Figure("c", "ms", 1.0),
    )
    report = SpeedReport("demo", figures, json.dumps({"k": [1]}), ("note",))
    assert report.targets_met is False and report.missed == (figures[1],)
    assert SpeedReport("demo", figures[:1]).targets_met is True
    assert SpeedReport("demo", figures[2:]).targets_met is None
    data = json.loads(json.dumps(report.to_json()))
    assert data["targets_met"] is False and data["details"] == {"k": [1]}
    assert SpeedReport.from_json(data) == SpeedReport(
        "demo", figures, json.dumps({"k": [1]}, sort_keys=True), ("note",)
    )
    text = report.format_text()
    assert "targets not met: 1 of 2" in text and "note: note" in text


def test_env_measurement_is_torch_free_library_code() -> None:
    code = (
        "import sys; sys.modules['torch'] = None; "  # any import of torch fails
        "import mrpp_agents.bench.speed.env_measure as m; "
        "assert m.main(['--help']) == 0"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_measure_env_tiny_scene() -> None:
    settings = EnvSpeedSettings(steps=3, lidar_calls=2, expert_worlds=1, obstacle_counts=(4,),
                                n_robots=3, lidar_rays=16, local_map_size=8)  # fmt: skip
    details = measure_env(settings)
    block = details["mrpp"]["4"]
    assert block["labels_on"]["steps"] == 3 and block["labels_on"]["config"]["n_robots"] == 3
    assert details["meta"]["seed"] == 0 and "threads" in details["meta"]
    figures = env_figures(details)
    names = [(f.subject, f.quantity) for f in figures]
    assert ("env, labels off, 4 obstacles", "env-steps/s") in names
    assert ("expert build, 4 obstacles", "ms") in names
    assert sum(f.target is not None for f in figures) == 3
    assert all(f.value > 0 for f in figures if f.quantity != "fast-path steps")
    acting = block["expert_acting"], block["expert_acting_pymunk"]
    assert [b["config"]["physics_fast_path"] for b in acting] == [True, False]
    assert acting[1]["fast_path_fraction"] == 0.0 and all(b["actions"] == "expert" for b in acting)
    assert ("env, labels on, expert acting, 4 obstacles", "fast-path steps") in names
    memory = block["memory_off"], block["memory_on"]
    assert [b["config"].get("memory_scale", 0) for b in memory] == [0, 2]
    assert any(s.startswith("env, labels off, 4 obstacles: obstacle memory off") for s, _ in names)
    # with a VMAS block the ratio figure appears, computed from the two rates
    rate = block["labels_off"]["env_steps_per_s"]
    details["vmas"] = {"single": {"num_envs": 1, "env_steps_per_s": rate / 50},
                       "batched": {"num_envs": 32, "env_steps_per_s": rate / 25}}  # fmt: skip
    ratio = env_figures(details)[-1]
    assert ratio.quantity == "×" and ratio.value == pytest.approx(50.0) and ratio.met


def test_interleaved_timing_runs_each_config_on_the_same_episodes() -> None:
    from mrpp_agents.bench.speed.timing import time_envs
    from mrpp_env import EnvConfig

    config = EnvConfig(n_robots=4, n_obstacles=6, lidar_rays=16, local_map_size=8,
                       max_cycles=10)  # fmt: skip
    a, b, c = time_envs([config, config, config.replace(physics_fast_path=False)], 25, 3,
                        actions="expert")  # fmt: skip
    assert a["steps"] == b["steps"] == c["steps"] == 25
    assert a["episodes_finished"] == b["episodes_finished"] >= 2  # resets happened, alike
    assert a["fast_path_fraction"] == b["fast_path_fraction"] > 0.0 == c["fast_path_fraction"]
    with pytest.raises(ValueError, match="expert_labels=True"):
        time_envs([config.replace(expert_labels=False)], 2, 0, actions="expert")
    with pytest.raises(ValueError, match="actions must be one of"):
        time_envs([config], 2, 0, actions="greedy")


def test_measure_env_scaling_sizes(monkeypatch) -> None:
    from mrpp_agents.bench.speed import env_measure as env_speed

    monkeypatch.setattr(env_speed, "SCALES", ((3, 6.0, 2), (6, 9.0, 4)))
    settings = EnvSpeedSettings(steps=2, lidar_calls=1, expert_worlds=1, obstacle_counts=(2,),
                                n_robots=3, lidar_rays=16, local_map_size=8, scaling=True,
                                scale_steps=3)  # fmt: skip
    details = measure_env(settings)
    rows = details["scaling"]
    assert [(r["robots"], r["obstacles"], r["steps"]) for r in rows] == [(3, 2, 3), (6, 4, 3)]
    assert rows[1]["config"]["arena_size"] == 9.0 and not rows[1]["config"]["expert_labels"]
    figures = {(f.subject, f.quantity): f for f in env_figures(details)}
    ratio = figures[("scaling, 3 robots over 6 robots", "agent-steps/s ratio")]
    assert ratio.value == pytest.approx(rows[0]["agent_steps_per_s"] / rows[1]["agent_steps_per_s"])
    assert ratio.target is not None and ratio.target.bound == env_speed.TARGET_SCALING_RATIO
    reset = figures[("scaling, 6 robots, 9 m, 4 obstacles", "reset ms")]
    assert reset.target is not None and reset.value > 0
    assert figures[("scaling, 3 robots, 6 m, 2 obstacles", "reset ms")].target is None
    off = figures[("env, labels off, 2 obstacles", "env-steps/s")]
    assert off.target is not None and off.target.bound == env_speed.TARGET_LABELS_OFF == 3000
    del details["meta"]["targets"]  # a report from before: judged by its own targets
    legacy = {(f.subject, f.quantity): f for f in env_figures(details)}
    assert legacy[("env, labels off, 2 obstacles", "env-steps/s")].target.bound == 1000
    with pytest.raises(ValueError, match="scaling"):
        EnvSpeedSettings(scaling="yes")


def test_env_settings_and_cli_errors_name_the_value(capsys) -> None:
    with pytest.raises(ValueError, match=r"EnvSpeedSettings\.steps must be an integer >= 1, got 0"):
        EnvSpeedSettings(steps=0)
    from mrpp_agents.bench.speed.env_measure import main

    with pytest.raises(SystemExit) as exit_info:
        main(["--lidar-calls", "-5"])
    assert exit_info.value.code == 2
    assert "EnvSpeedSettings.lidar_calls must be an integer >= 1, got -5" in capsys.readouterr().err


def _data_details(rate: float) -> dict:
    gen = [
        {
            "dataset": d,
            "snapshots": 100,
            "seconds": 1.0,
            "snapshots_per_s": rate,
            "bytes_per_snapshot": 8000.0,
            "shards": 1,
        }
        for d in ("simple-grid", "complex-grid")
    ]
    return {"snapshots": 100, "workers": 2, "generation": gen,
            "loader": [{"num_workers": 0, "batches": 5, "first_epoch_s": 0.1, "seconds": 0.05,
                        "batches_per_s": 100.0, "snapshots_per_s": 1600.0}],
            "train_step": {"model": "cnn", "robots": 240, "teams": 16, "parameters": 1,
                           "torch_threads": 2, "step_s": 0.4, "steps": 1}}  # fmt: skip


def test_data_benchmark_exits_0_when_a_target_is_missed(monkeypatch, tmp_path, capsys) -> None:
    """A busy machine generates 32–79 snapshots/s against the target of 100: the command
    reports it as not met and exits 0 (it used to exit 1)."""
    pytest.importorskip("torch")
    from mrpp_agents.bench.speed import data

    monkeypatch.setattr(data, "measure", lambda settings, out=None: _data_details(45.0))
    out = tmp_path / "data.json"
    assert data.main(["--snapshots", "100", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["targets_met"] is False
    missed = [f["subject"] for f in report["figures"] if f.get("met") is False]
    assert missed == ["generation simple-grid, 2 workers", "generation complex-grid, 2 workers"]
    assert "NOT MET" in capsys.readouterr().out
    loader = next(f for f in report["figures"] if f["subject"].startswith("loader"))
    assert loader["value"] == 10.0 and loader["target"] == {"op": "<", "bound": 400.0}
    step = report["figures"][-1]
    assert step["subject"] == "training step, cnn, 16 teams"  # the real CNN, no stand-in
    with pytest.raises(SystemExit):
        data.main(["--snapshots", "2"])
    assert "DataSpeedSettings.snapshots must be an integer >= 8, got 2" in capsys.readouterr().err


def test_policy_and_legacy_figures() -> None:
    pytest.importorskip("torch")
    from mrpp_agents.bench.speed import figures_from_details

    row = {"model": "geognn", "hops": 2, "parameters": 826217, "message_bytes_per_step": 1024,
           "train_snapshots_per_s": 47.9, "train_step_ms": 334.0, "team_inference_ms": 12.5,
           "decentralised_ms_per_robot": 5.75}  # fmt: skip
    figures = figures_from_details("policy", {"device": "cpu", "hops": 2, "rows": [row]})
    assert [f.quantity for f in figures][:2] == ["parameters", "message bytes/step"]
    assert figures[0].subject == "geognn, 2 hops" and figures[0].value == 826217
    legacy = _data_details(437.8)
    del legacy["train_step"]["model"]  # the pre-report script's stand-in
    assert figures_from_details("data", legacy)[-1].subject.startswith("training step, Mini-VGG")
    with pytest.raises(ValueError, match="speed benchmark must be one of"):
        figures_from_details("gpu", {})
    assert math.isfinite(figures_from_details("data", legacy)[0].value)


def test_policy_benchmark_flops_peak_and_cnn_setups(tmp_path) -> None:
    torch = pytest.importorskip("torch")
    import mrpp_env
    from mrpp_agents.bench.speed import figures_from_details, policy
    from mrpp_agents.data.loading import make_loader
    from mrpp_env.datasets import generate_dataset

    generate_dataset("simple-grid", 6, tmp_path, progress=False,
                     base_config=mrpp_env.EnvConfig(n_robots=3, n_obstacles=5))  # fmt: skip
    loader = make_loader(tmp_path, "train", batch_size=2, shuffle=False)
    batch = next(iter(loader))
    threads = torch.get_num_threads()
    setups = {"float32": {}, "channels-last, 1 thread": {"channels_last": True, "threads": 1}}
    rows = policy.time_cnn_setups(batch, 1, setups)
    assert torch.get_num_threads() == threads  # restored
    assert [r["setup"] for r in rows] == list(setups) and rows[0]["speedup"] == 1.0
    assert rows[1]["threads"] == 1 and rows[1]["train_snapshots_per_s"] > 0
    peak = policy.fp32_peak_gflops(1, repeats=1)
    assert peak["sgemm"] > 0 and peak["flop_per_cycle"] in (8, 32, 64)
    profile = policy.profile_cnn_step(batch, loader)
    assert math.isclose(sum(profile["self_cpu_shares"].values()), 1.0)
    assert profile["self_cpu_shares"]["convolution"] > 0 and profile["batch_assembly_ms"] > 0

    def step() -> None:  # one 3x3 convolution of 1 -> 1 channel on 4x4, forward only
        torch.nn.functional.conv2d(torch.ones(1, 1, 4, 4), torch.ones(1, 1, 3, 3), padding=1)

    assert policy._step_gflop(step) * 1e9 == 2 * 9 * 16
    row = {"model": "cnn", "hops": 0, "parameters": 1, "message_bytes_per_step": 0,
           "train_snapshots_per_s": 10.0, "train_step_ms": 1.6e3, "train_gflops": 25.0,
           "train_gflop_per_step": 40.0, "team_inference_ms": 1.0,
           "decentralised_ms_per_robot": 1.0, "onnx_ms_per_robot": 2.5}  # fmt: skip
    details = {"device": "cpu", "hops": 2, "rows": [row], "cnn_setups": rows,
               "fp32_peak_gflops": {**peak, "nominal": 100.0}, "load_average": [1.0, 2.0],
               "cnn_profile": profile}  # fmt: skip
    listed = figures_from_details("policy", details)
    figures = {(f.subject, f.quantity): f.value for f in listed}
    assert figures[("cnn", "training share of nominal peak")] == 0.25
    onnx = next(f for f in listed if f.quantity == "onnx decision ms/robot")
    assert onnx.value == 2.5 and onnx.met is False  # the 2 ms target
    assert figures[("cnn training, channels-last, 1 thread", "speed-up")] == rows[1]["speedup"]
    text = policy.report(details).format_text()
    assert "load average 1.00" in text and "batch assembly" in text
