"""The ``mrpp demo`` main job and the examples run end to end."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from PIL import Image

from mrpp_env.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_demo_prints_metrics_and_writes_gif(tmp_path, capsys) -> None:
    out = tmp_path / "demo.gif"
    assert (
        main(["demo", "--seed", "1", "--robots", "4", "--obstacles", "10", "--out", str(out)]) == 0
    )
    text = capsys.readouterr().out
    metrics = json.loads(text[: text.rindex("}") + 1])
    assert metrics["seed"] == 1 and metrics["n_robots"] == 4
    assert 0.0 <= metrics["success_rate"] <= 1.0
    with Image.open(out) as gif:
        assert gif.n_frames >= 2 and gif.size == (512, 512)


def test_demo_bad_config_is_one_clear_line(capsys) -> None:
    assert main(["demo", "--robots", "0", "--out", "unused.gif"]) == 2
    assert "EnvConfig.n_robots must be an integer >= 1, got 0" in capsys.readouterr().err


def test_custom_policy_example_runs(tmp_path) -> None:
    result = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "custom_policy.py"), "--maps", "1"],
        capture_output=True,
        text=True,
        check=True,
        timeout=300,
    )
    assert "goal-seeking: success" in result.stdout


def test_examples_policies_evaluate_from_the_command_line(tmp_path, capsys) -> None:
    """``mrpp evaluate --policy examples/FILE.py:ATTR`` — a Policy class and a team function."""
    import pytest

    pytest.importorskip("torch")
    from mrpp_agents.cli import main as mrpp

    small = ["--maps", "1", "--env", "n_robots=3", "--env", "n_obstacles=5"]
    for spec, safety in (
        ("plug_in_policy.py:TowardGoal", "on"),
        ("custom_policy.py:goal_seeking_policy", "off"),
    ):
        out = tmp_path / spec.split(".")[0]
        argv = ["evaluate", "--policy", str(ROOT / "examples" / spec), "--safety", safety]
        assert mrpp([*argv, *small, "--out", str(out)]) == 0
        data = json.loads((out / "evaluation.json").read_text())
        assert data["safety"] is (safety == "on") and len(data["per_map"][0]["reached"]) == 3
        assert "success_rate" in capsys.readouterr().out
