"""The ``mrpp demo`` main job and the examples run end to end."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from PIL import Image

from mrpp_env.cli import main

ROOT = Path(__file__).resolve().parents[1]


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
