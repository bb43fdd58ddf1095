"""The two experiments as harness presets (:mod:`mrpp_agents.bench.experiments`): their
plans, the new record kinds through ``results.json``, resume, their paired statistics
against the two-level bootstrap on a literal example, tiny end-to-end runs, and the
checked-in reports re-rendered from their cached evaluations."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")

from mrpp_agents.bc.config import TrainConfig  # noqa: E402
from mrpp_agents.bench import PRESETS, BenchResults, Preset, harness, plan, run_bench  # noqa: E402
from mrpp_agents.bench.bootstrap import draw, percentile_interval  # noqa: E402
from mrpp_agents.bench.experiments import DaggerGain, FinetuneGain  # noqa: E402
from mrpp_agents.bench.paired import EPISODES_FILE, closed_loop_difference, save_episodes  # noqa: E402
from mrpp_agents.bench.records import (  # noqa: E402
    CompareRecord,
    DaggerRecord,
    DiagnosticsRecord,
    FinetuneRecord,
    GapRecord,
    RolloutRecord,
    RunContext,
    Summary,
)
from mrpp_agents.bench.records.checks import seal  # noqa: E402
from mrpp_agents.bench.records.diagnostics import DATA, ROUNDS  # noqa: E402
from mrpp_agents.bench.records.finetune import PROGRESS  # noqa: E402
from mrpp_agents.bench.report.dagger_gain import dagger_gain_markdown  # noqa: E402
from mrpp_agents.bench.report.finetune_gain import finetune_report, rerender_legacy  # noqa: E402
from mrpp_agents.dagger import DATA_DIR, ROUNDS_FILE, DaggerConfig  # noqa: E402
from mrpp_agents.rl.config import PROGRESS_FILE, FinetuneConfig  # noqa: E402
from mrpp_env import EnvConfig  # noqa: E402
from mrpp_env.metrics import METRICS, EpisodeRecord, summarize  # noqa: E402

ROOT = Path(__file__).resolve().parents[3]
SR = METRICS["success_rate"]


def _map(reached, lengths, path) -> EpisodeRecord:
    reached = np.array(reached, dtype=bool)
    return EpisodeRecord(
        reached=reached,
        path_length=np.array(path, dtype=float),
        expert_length=np.array(lengths, dtype=float),
        collisions=np.zeros(len(reached), dtype=np.int64),
        reach_step=np.where(reached, 10, -1),
        steps=20,
        max_cycles=20,
    )


WORLDS = ([1.0, 2.0], [1.5, 3.0], [2.0, 2.5], [1.0, 4.0])
"""Four literal worlds of two robots (expert start→goal lengths)."""


def _policy(home: list[list[bool]], stretch: float) -> list[EpisodeRecord]:
    return [_map(h, w, [x * stretch for x in w]) for h, w in zip(home, WORLDS, strict=True)]


BC = _policy([[1, 0], [1, 1], [0, 0], [1, 0]], 1.3)
RUNS = (
    _policy([[1, 1], [1, 1], [0, 1], [1, 0]], 1.2),
    _policy([[1, 0], [1, 1], [1, 0], [1, 1]], 1.25),
)
EXPERT = _policy([[1, 1], [1, 1], [1, 1], [1, 1]], 1.05)


def _finished_rollout(root: Path, preset: Preset, cell: RolloutRecord, records) -> None:
    """``cell`` as if it ran: its episodes saved and its record sealed in ``root``."""
    out = root / "runs" / cell.key
    out.mkdir(parents=True, exist_ok=True)
    save_episodes(out / EPISODES_FILE, records)
    done = cell.finished(summary=Summary.from_json(summarize(records, seed=cell.eval_seed(preset))),
                         maps=len(records), run_dir=cell.model)  # fmt: skip
    harness._save_record(root, seal(done, RunContext(preset, root)))


def _finetune_preset(**changes) -> Preset:
    gain = FinetuneGain(seeds=(0, 1), test_maps=len(WORLDS), test_seed=2, **changes)
    return Preset(name="finetune-gain", tables=("finetune",), finetune=gain)


# --------------------------------------------------------------------------- plans


def test_experiment_presets_plan_their_cells_and_only_theirs() -> None:
    keys = [c.key for s in plan(PRESETS["finetune-gain"]) for c in s]
    assert keys == [
        "finetune/s0", "finetune/s1", "finetune/s2",
        "finetune/complex/bc", *(f"finetune/complex/finetuned/s{s}" for s in range(3)),
        *(f"compare/finetune/complex/s{s}--vs--bc" for s in range(3)),
        "compare/finetune/complex/finetuned--vs--bc",
    ]  # fmt: skip
    dagger = [c.key for s in plan(PRESETS["dagger-gain"]) for c in s]
    for key in (
        "table2/complex/geognn/h2/dagger-last/safety-off",
        "gap/complex/cnn/h2/last",
        "diagnostics/complex/cnn/h2",
        "compare/table2/complex/cnn-h2-dagger-safety-off--vs--cnn-h2-safety-off",
    ):
        assert key in dagger, key  # fmt: skip
    new_kinds = {"finetune", "gap", "diagnostics"}
    for name in ("smoke", "quick", "cpu", "paper"):
        cells = [c for s in plan(PRESETS[name]) for c in s]
        assert not [c.key for c in cells if type(c).kind in new_kinds]
        assert all(getattr(c, "safety", True) and not getattr(c, "last", False) for c in cells)
    with pytest.raises(ValueError, match="runs none of these"):
        plan(PRESETS["finetune-gain"], ["table1"])
    with pytest.raises(ValueError, match=r"Preset\.finetune must be set exactly when"):
        Preset(name="x", tables=("finetune",))
    with pytest.raises(ValueError, match=r"Preset\.dagger_gain must be None unless dagger"):
        dataclasses.replace(PRESETS["smoke"], dagger_gain=DaggerGain())


def test_paper_presets_keep_their_json_and_hash() -> None:
    """The experiment fields are left out of a paper preset's JSON: its records'
    ``preset_sha256`` are what they were, so old bench folders resume."""
    for name in ("smoke", "quick", "cpu", "paper"):
        data = PRESETS[name].to_json()
        assert not {"tables", "eval_seed", "finetune", "dagger_gain"} & set(data)
    for name in ("finetune-gain", "dagger-gain"):
        preset = PRESETS[name]
        assert Preset.from_json(json.loads(json.dumps(preset.to_json()))) == preset


def test_file_names_spelled_in_the_records_are_the_packages() -> None:
    assert (PROGRESS, ROUNDS, DATA) == (PROGRESS_FILE, ROUNDS_FILE, DATA_DIR)


# --------------------------------------------------------------------------- records


def test_new_kinds_round_trip_through_results_json(tmp_path) -> None:
    summary = Summary.from_json(summarize(BC, seed=0))
    records = (
        FinetuneRecord(seed=1).finished(run_dir="runs/finetune/s1", timesteps=64,
                                        best_timesteps=32, best_val_success_rate=1.0,
                                        best=json.dumps({"timesteps": 32, "success_rate": 1.0})),
        RolloutRecord(table="finetune", map_type="complex", model="bc").finished(
            summary=summary, maps=4, run_dir="geognn-pretrained"),
        GapRecord(map_type="complex", model="cnn", hops=2, safety=False).finished(
            maps=4, gap_closed=0.25, gap_ci_low=-0.1, gap_ci_high=0.6, expert=summary),
        DiagnosticsRecord(map_type="complex", model="cnn", hops=2).finished(
            run_dir="runs/dagger/complex/cnn/h2", details=json.dumps({"fit": {"x": None}})),
    )  # fmt: skip
    results = BenchResults(preset=PRESETS["dagger-gain"], environment=(("torch", "x"),),
                           records=records)  # fmt: skip
    path = tmp_path / "results.json"
    path.write_text(json.dumps(results.to_json()))
    back = BenchResults.load(path)
    assert back.unreadable == () and back.preset == PRESETS["dagger-gain"]
    # (compared as JSON text: a latency over no decisions is NaN, and NaN != NaN)
    assert json.dumps([r.to_json() for r in back.records]) == json.dumps(
        [r.to_json() for r in results.records]
    )
    ft = next(r for r in back.records if isinstance(r, FinetuneRecord))
    assert ft.best_row == {"success_rate": 1.0, "timesteps": 32}
    assert ft.to_json()["best"] == {"success_rate": 1.0, "timesteps": 32}  # an object


# --------------------------------------------------------------------------- statistics


def test_finetune_comparisons_are_the_two_level_bootstrap_and_resume(tmp_path, monkeypatch):
    """Literal episodes in a bench folder: the harness runs only the comparison cells
    (the others are finished), whose numbers are bootstrap.py's two-level bootstrap —
    per run the paired one over maps (generator seed test_seed = 2), over the runs the
    maps and the training seeds drawn (seed 0) — checked against a literal resampling;
    a second run runs nothing; the report holds the same numbers."""
    preset = _finetune_preset()
    stages = plan(preset)
    for cell in stages[0]:  # the fine-tuning runs, finished
        harness._save_record(tmp_path, cell.finished(
            run_dir=f"runs/{cell.key}", timesteps=64, best_timesteps=32,
            best_val_success_rate=0.9, best=json.dumps({"timesteps": 32})))  # fmt: skip
    for cell in stages[1]:
        _finished_rollout(tmp_path, preset, cell, BC if cell.seed is None else RUNS[cell.seed])
    ran, real = [], harness.run_cell
    monkeypatch.setattr(harness, "run_cell", lambda c, p, o: ran.append(c.key) or real(c, p, o))
    results = run_bench(preset, out=tmp_path, progress=False)
    assert ran == [c.key for c in stages[2]]
    by_key = {c["key"]: c for c in results["cells"]}
    assert all(c["status"] == "ok" for c in by_key.values())
    for s in (0, 1):
        diff = by_key[f"compare/finetune/complex/s{s}--vs--bc"]["diff"]
        assert diff == closed_loop_difference([BC], [RUNS[s]], seed=2)
        picks = draw(len(WORLDS), 1, 1, seed=2).worlds
        literal = [SR([RUNS[s][m] for m in row]) - SR([BC[m] for m in row]) for row in picks]
        lo, hi = percentile_interval(np.array(literal))
        assert (diff["success_rate"]["ci_low"], diff["success_rate"]["ci_high"]) == (lo, hi)
    recipe = by_key["compare/finetune/complex/finetuned--vs--bc"]
    assert recipe["seeds"] == [0, 1] and recipe["maps"] == len(WORLDS)
    assert recipe["diff"] == closed_loop_difference([BC], list(RUNS), seed=0)
    d = draw(len(WORLDS), 1, 2, seed=0)
    literal = [
        np.mean([SR([RUNS[j][m] for m in row]) for j in d.candidate[k]]) - SR([BC[m] for m in row])
        for k, row in enumerate(d.worlds)
    ]
    lo, hi = percentile_interval(np.array(literal))
    assert recipe["diff"]["success_rate"]["ci_low"] == pytest.approx(lo, abs=1e-12)
    assert recipe["diff"]["success_rate"]["ci_high"] == pytest.approx(hi, abs=1e-12)
    report = json.loads((tmp_path / "finetune_gain.json").read_text())
    assert report == finetune_report(BenchResults.load(tmp_path / "results.json"))
    assert report["recipe_gain"]["success_rate"] == [
        recipe["diff"]["success_rate"][k] for k in ("value", "ci_low", "ci_high")
    ]
    assert [s["best"] for s in report["seeds"]] == [{"timesteps": 32}] * 2  # fmt: skip
    assert "| mean of 2 seeds |" in (tmp_path / "tables.md").read_text()

    def boom(*args):
        raise AssertionError("a finished cell ran again")

    monkeypatch.setattr(harness, "run_cell", boom)
    again = run_bench(preset, out=tmp_path, progress=False)
    assert json.dumps(again["cells"], sort_keys=True) == json.dumps(
        results["cells"], sort_keys=True
    )


def test_dagger_gain_cells_from_literal_episodes(tmp_path, monkeypatch, fake_cell) -> None:
    """The DAgger-gain rows: gap closed = (SR_d − SR_b) / (SR_e − SR_b) with its paired
    interval over the same drawn maps; DAgger − BC is the comparison cell's; a kept
    round 0 shows the last round too (``last="auto"``); the targets."""
    preset = dataclasses.replace(PRESETS["dagger-gain"], models=("cnn",), eval_maps=len(WORLDS),
                                 dagger_gain=DaggerGain(last="auto"))  # fmt: skip
    stages = plan(preset)
    runs = {"": BC, "dagger": RUNS[0], "dagger-last": RUNS[1]}
    for cell in (c for s in stages for c in s):
        if isinstance(cell, DaggerRecord):
            harness._save_record(tmp_path, cell.finished(
                run_dir="runs/d", init_run="runs/i", best_round=0, init_val_success_rate=0.5,
                best_val_success_rate=0.5))  # fmt: skip
        elif isinstance(cell, RolloutRecord):
            kind = "" if not cell.dagger else ("dagger-last" if cell.last else "dagger")
            _finished_rollout(tmp_path, preset, cell, EXPERT if cell.fixed else runs[kind])

    real = harness.run_cell

    def run(cell, p, out):
        if isinstance(cell, (GapRecord, CompareRecord)):
            return real(cell, p, out)
        if isinstance(cell, DiagnosticsRecord):
            return cell.finished(run_dir="runs/d", details=json.dumps(
                {"rounds": [{"round": "0"}], "on_policy": {}, "fit": {}}))  # fmt: skip
        return fake_cell(cell)

    monkeypatch.setattr(harness, "run_cell", run)
    run_bench(preset, out=tmp_path, progress=False)
    report = json.loads((tmp_path / "dagger_gain.json").read_text())
    assert [(c["safety"], [v["kind"] for v in c["variants"]]) for c in report["cells"]] == [
        (True, ["dagger", "dagger-last"]), (False, ["dagger", "dagger-last"])]  # fmt: skip
    e, b, d = SR(EXPERT), SR(BC), SR(RUNS[0])
    on = report["cells"][0]
    gap = on["variants"][0]["gap_closed"]
    assert gap["value"] == pytest.approx((d - b) / (e - b))
    picks = draw(len(WORLDS), 1, 1, seed=0).worlds
    ratios = []
    for row in picks:
        sr = [SR([r[m] for m in row]) for r in (EXPERT, BC, RUNS[0])]
        if sr[0] - sr[1] > 1e-12:
            ratios.append((sr[2] - sr[1]) / (sr[0] - sr[1]))
    assert (gap["ci_low"], gap["ci_high"]) == (np.percentile(ratios, 2.5),
                                               np.percentile(ratios, 97.5))  # fmt: skip
    paired = closed_loop_difference([BC], [RUNS[0]], seed=0)
    assert on["variants"][0]["paired_difference"]["success_rate"] == paired["success_rate"]
    assert on["expert"]["success_rate"]["value"] == 1.0 and on["maps"] == len(WORLDS)
    assert on["variants"][0]["target_met"] is (gap["value"] >= 0.5)
    assert report["rounds"] == {"cnn": [{"round": "0"}]}
    md = (tmp_path / "dagger_gain.md").read_text()
    assert md == dagger_gain_markdown(report) and "DAgger last round (3)" in md


# --------------------------------------------------------------------------- end to end


TINY_ENV = {"n_robots": 3, "n_obstacles": 4, "max_cycles": 30}
"""The tiny fine-tuning budget of ``tests/mrpp_agents/rl/rl_support.py`` (``_tiny``)."""


def test_tiny_finetune_preset_end_to_end(tmp_path) -> None:
    config = FinetuneConfig(timesteps=32, n_envs=1, n_steps=32, batch_size=16, n_epochs=1,
                            critic_warmup=0, env_overrides=TINY_ENV, eval_every=32,
                            eval_maps=1, safety=False)  # fmt: skip
    gain = FinetuneGain(config=config, seeds=(0, 1), test_maps=2, test_seed=0)
    preset = Preset(name="finetune-gain", tables=("finetune",), env=EnvConfig(**TINY_ENV),
                    finetune=gain)  # fmt: skip
    results = run_bench(preset, out=tmp_path, progress=False)
    assert [c["status"] for c in results["cells"]] == ["ok"] * 8, results["cells"]
    report = json.loads((tmp_path / "finetune_gain.json").read_text())
    assert [s["seed"] for s in report["seeds"]] == [0, 1]
    assert report["settings"]["timesteps"] == 32 and report["settings"]["set"]["n_envs"] == 1
    assert (tmp_path / "runs" / "finetune" / "s1" / "best.pt").is_file()
    assert "## RL fine-tuning gain" in (tmp_path / "tables.md").read_text()


def test_tiny_dagger_gain_preset_end_to_end(tmp_path) -> None:
    preset = Preset(
        name="dagger-gain", datasets=("complex-random",), snapshots=20, models=("cnn",),
        hops=(1,), eval_maps=1, eval_map_types=("complex",), table2_hops=1,
        env=EnvConfig(n_robots=5, n_obstacles=10),
        train=TrainConfig(epochs=1, iterations=2, batch_size=4), rules=(), ceiling_labels=0,
        edge_drop=False, tables=("table1", "table2"), dagger_gain=DaggerGain(last="always"),
        dagger=DaggerConfig(rounds=1, episodes_per_round=1, steps_per_round=2, val_maps=1,
                            batch_size=4),
    )  # fmt: skip
    results = run_bench(preset, out=tmp_path, progress=False)
    assert {c["status"] for c in results["cells"]} == {"ok"}, results["cells"]
    report = json.loads((tmp_path / "dagger_gain.json").read_text())
    assert len(report["cells"]) == 2 and report["on_policy"]["cnn"]["round-001"]["robot_states"]
    assert set(report["fit"]["cnn"]) == {"bc", "dagger_best", "dagger_last"}


# --------------------------------------------------------------------------- re-render


def test_checked_in_reports_rerender_from_their_cached_evaluations(tmp_path) -> None:
    """``--rerender``'s paths: the checked-in DAgger table from its JSON, and a
    fine-tuning report from its eval files through the harness's statistics, byte for
    byte; a report its evaluations do not reproduce is refused."""
    dagger = ROOT / "results" / "dagger"
    report = json.loads((dagger / "dagger_gain.json").read_text())
    assert dagger_gain_markdown(report) == (dagger / "dagger_gain.md").read_text()
    source = ROOT / "results" / "finetune_gain" / "geognn_recipe_test2"
    for f in ["finetune_gain.json", "eval_bc.json", *(f"eval_s{s}.json" for s in range(3))]:
        shutil.copyfile(source / f, tmp_path / f)
    stale = json.loads((source / "finetune_gain.json").read_text())
    stale["recipe_gain"] = {}
    (tmp_path / "finetune_gain.json").write_text(json.dumps(stale))
    rerender_legacy(tmp_path)
    assert (tmp_path / "finetune_gain.json").read_bytes() == (
        source / "finetune_gain.json").read_bytes()  # fmt: skip
    stale["seeds"][0]["paired_difference"]["success_rate"][0] += 1e-9
    (tmp_path / "finetune_gain.json").write_text(json.dumps(stale))
    with pytest.raises(ValueError, match="does not reproduce"):
        rerender_legacy(tmp_path)
