"""The closed-loop table (mrpp_agents.bench.closed_loop_table, benchmarks/closed_loop_table.py):
runs and rules on the same worlds, means over seeds, differences to the baseline, caches."""

from __future__ import annotations

import argparse
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from checkpoint_support import started_run  # noqa: E402

import mrpp_env  # noqa: E402
from mrpp_agents.bench.closed_loop_table import closed_loop_table, markdown  # noqa: E402
from mrpp_agents.bench.episodes import episodes_cache_file  # noqa: E402
from mrpp_agents.nn import PolicyNet  # noqa: E402

ENV = mrpp_env.EnvConfig(n_robots=4, n_obstacles=8, max_cycles=12)
ROOT = Path(__file__).resolve().parents[3]


def _runs(tmp_path: Path) -> list[Path]:
    runs = []
    for seed in (0, 1):
        torch.manual_seed(seed)
        started_run(tmp_path / f"cnn-s{seed}", PolicyNet("cnn", hops=0, map_size=40))
        runs.append(tmp_path / f"cnn-s{seed}")
    return runs


def test_table_pairs_runs_and_rules_on_the_same_worlds(tmp_path) -> None:
    runs = _runs(tmp_path)
    arms = {"BC": runs, "expert": ["expert"], "greedy-safe": ["greedy-safe"]}
    pairs = [("expert", "greedy-safe")]
    table = closed_loop_table(
        arms, ENV, 3, 0, tmp_path / "cache", baseline="BC", samples=50, pairs=pairs
    )
    bc = table["arms"]["BC"]
    assert len(bc["per_seed"]) == 2 and bc["per_seed"][0]["robots"] == 3 * ENV.n_robots
    mean_sr = (bc["per_seed"][0]["success_rate"] + bc["per_seed"][1]["success_rate"]) / 2
    assert bc["mean"]["success_rate"] == pytest.approx(mean_sr)
    expert = table["arms"]["expert"]["mean"]["success_rate"]
    diff = table["differences"]["expert − BC"]["success_rate"]
    assert diff["value"] == pytest.approx(expert - mean_sr)  # equal teams on every map
    assert diff["ci_low"] <= diff["value"] <= diff["ci_high"]
    assert set(table["differences"]) == {"expert − BC", "greedy-safe − BC", "expert − greedy-safe"}
    rule = table["arms"]["greedy-safe"]["mean"]["success_rate"]
    assert table["differences"]["expert − greedy-safe"]["success_rate"]["value"] == pytest.approx(
        expert - rule
    )
    file = episodes_cache_file(ENV, 3, 0)
    assert (tmp_path / "cache" / f"expert--{file}").is_file() and (runs[1] / file).is_file()
    again = closed_loop_table(
        arms, ENV, 3, 0, tmp_path / "cache", baseline="BC", samples=50, pairs=pairs
    )
    assert json.dumps(again, sort_keys=True) == json.dumps(table, sort_keys=True)
    text = markdown(table)
    assert "| BC | 2 |" in text and "| expert |" in text and "| expert − BC |" in text


def test_bad_baseline_and_bad_arm_are_named(tmp_path) -> None:
    with pytest.raises(ValueError, match="baseline names 'DAgger'"):
        closed_loop_table({"BC": ["expert"]}, ENV, 1, 0, tmp_path, baseline="DAgger")
    with pytest.raises(ValueError, match="pairs names 'X'"):
        closed_loop_table({"BC": ["expert"]}, ENV, 1, 0, tmp_path, pairs=[("BC", "X")])
    spec = importlib.util.spec_from_file_location("clt", ROOT / "benchmarks/closed_loop_table.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.parse_arm("BC=a,b") == ("BC", ["a", "b"])
    with pytest.raises(argparse.ArgumentTypeError, match="LABEL=POLICY"):
        module.parse_arm("BC")
    assert module.parse_pair("a:b") == ("a", "b")
    with pytest.raises(argparse.ArgumentTypeError, match="CANDIDATE:BASELINE"):
        module.parse_pair("ab")


def test_a_trail_run_plays_and_caches_on_its_trail_config(tmp_path) -> None:
    """A run trained with the own-trail channel plays the table's worlds with its
    ``trail_length`` (4 map channels) and its cache is named by that config."""
    from mrpp_agents.bench.episodes import policy_episodes
    from mrpp_agents.runs.checkpoint import BEST_FILE
    from mrpp_agents.runs.rundir import RunDir

    torch.manual_seed(0)
    net = PolicyNet("cnn", hops=0, map_size=40, in_channels=4)
    run = RunDir(tmp_path / "trail")
    run.start({"model": net.config(), "training": {}, "data": {"trail_length": 3}}, {})
    run.save(BEST_FILE, net.state_dict())
    records = policy_episodes(tmp_path / "trail", ENV, 2, 0, tmp_path / "cache")
    assert len(records) == 2
    assert (tmp_path / "trail" / episodes_cache_file(ENV.replace(trail_length=3), 2, 0)).is_file()
    assert not (tmp_path / "trail" / episodes_cache_file(ENV, 2, 0)).exists()


def test_knowing_experts_play_the_same_worlds_with_their_knowledge(tmp_path) -> None:
    """``expert-own`` / ``expert-own-memory``: the expert on the table's worlds with that
    ``expert_knowledge`` (the same worlds: the same global routes), cached apart."""
    from mrpp_agents.bench.episodes import policy_episodes

    # long walls: what lies beyond the 5 m lidar matters (small obstacles never do here)
    walls = ENV.replace(map_type="complex", n_obstacles=20, obstacle_lengths=(3.0, 4.0, 5.0))
    walls = walls.replace(max_cycles=30)
    full = policy_episodes("expert", walls, 3, 0, tmp_path / "cache")
    for name, knowledge in (("expert-own", "own"), ("expert-own-memory", "own-memory")):
        records = policy_episodes(name, walls, 3, 0, tmp_path / "cache")
        assert [r.expert_length.tolist() for r in records] == [
            r.expert_length.tolist() for r in full
        ]
        file = episodes_cache_file(walls.replace(expert_knowledge=knowledge), 3, 0)
        assert (tmp_path / "cache" / f"{name}--{file}").is_file()
    own = policy_episodes("expert-own", walls, 3, 0, tmp_path / "cache")
    # another expert: other moves on the same worlds
    assert any(not np.array_equal(a.path_length, b.path_length) for a, b in zip(full, own))
