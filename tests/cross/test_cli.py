"""The ``mrpp`` command line: where it lives, options derived from the configs, messages.

Commands that would train or evaluate for real are run with the library call replaced
by a recorder (``monkeypatch``): these tests are about what the CLI passes and prints.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import pytest

from mrpp_env.cli import ENV_COMMANDS, Flag, Options, Param, build_parser, dataclass_params

ROOT = Path(__file__).resolve().parents[2]


def _agents_cli():
    pytest.importorskip("torch")
    from mrpp_agents import cli

    return cli


def _parser(command: str, commands=None):
    """The parser with ``command``'s options built, and their Options."""
    commands = commands or _agents_cli().COMMANDS
    options = Options()
    parser, handler = build_parser("mrpp", commands, command, options)
    return parser, options


def _recorder(function, calls: list, result=None):
    """A stand-in with ``function``'s signature that records its keyword arguments."""
    import functools
    import inspect

    signature = inspect.signature(function)

    @functools.wraps(function)
    def record(*args, **kwargs):
        bound = signature.bind(*args, **kwargs)
        calls.append(dict(bound.arguments))
        return {} if result is None else result

    return record


def _help(command: str, commands=None) -> str:
    parser, _ = _parser(command, commands)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[command].format_help()


# ---------------------------------------------------------------- where it lives


def test_env_cli_has_the_env_commands_and_runs_without_torch(tmp_path) -> None:
    """``python -m mrpp_env.cli`` and the ``mrpp`` script's env commands need no torch."""
    gif = tmp_path / "d.gif"
    code = f"""
import sys
sys.modules["torch"] = None  # any import of torch fails
from mrpp_env.cli import main as env_main
from mrpp_agents.cli import main
assert env_main(["demo", "--robots", "3", "--obstacles", "5", "--out", {str(gif)!r}]) == 0
assert main(["generate", "--help"]) == 0
rc = main(["train", "--help"])
print("train rc", rc)
assert not any(m == "torch" or m.startswith("torch.") for m in sys.modules if sys.modules[m])
"""
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=ROOT
    )
    assert result.returncode == 0, result.stderr
    assert gif.is_file()
    assert "train rc 1" in result.stdout
    line = [x for x in result.stderr.splitlines() if x.startswith("mrpp: error:")]
    assert len(line) == 1 and "torch" in line[0] and "mrpp-geognn[agents]" in line[0]
    assert "Traceback" not in result.stderr
    assert {c.name for c in ENV_COMMANDS} == {"demo", "generate", "dataset-stats"}


def test_agents_cli_has_every_command() -> None:
    cli = _agents_cli()
    names = [c.name for c in cli.COMMANDS]
    assert names == [
        "demo",
        "generate",
        "dataset-stats",
        "train",
        "evaluate",
        "finetune",
        "dagger",
        "export",
        "bench",
    ]
    text = (ROOT / "pyproject.toml").read_text()
    assert 'mrpp = "mrpp_agents.cli:main"' in text
    assert 'mrpp-env = "mrpp_env.cli:main"' in text


def test_missing_optional_dependency_is_one_line_naming_the_extra(monkeypatch, capsys) -> None:
    cli = _agents_cli()
    for name in [m for m in sys.modules if m.startswith("mrpp_agents.rl")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)
    assert cli.main(["finetune", "--help"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "stable_baselines3" in err[0] and "pip install 'mrpp-geognn[rl]'" in err[0]


# ----------------------------------------------------------- options from configs


@dataclass(frozen=True)
class _Toy:
    count: int = 3
    rate: float | None = 0.5
    widths: tuple[int, ...] = (4, 4)
    on: bool = True
    kind: Literal["a", "b"] = "a"
    extra: dict = field(default_factory=dict)
    note: str = field(default="hi", metadata={"help": "a note"})


def test_options_are_derived_from_dataclass_fields() -> None:
    parser = argparse.ArgumentParser()
    options = Options()
    options.add(parser, dataclass_params(_Toy), {"count": Flag(names=("--n", "--count"))})
    argv = "--n 5 --rate none --widths 1,2,3 --on off --kind b --extra k=1 --extra s=x"
    args = parser.parse_args(argv.split())
    assert options.given(args, "_Toy") == {
        "count": 5,
        "rate": None,
        "widths": (1, 2, 3),
        "on": False,
        "kind": "b",
        "extra": {"k": 1, "s": "x"},
    }
    # nothing given -> nothing passed: the dataclass applies its own defaults
    assert options.given(parser.parse_args([]), "_Toy") == {}
    text = parser.format_help()
    for shown in ("(default: 3)", "(default: 0.5)", "(default: 4,4)", "(default: on)"):
        assert shown in text
    assert "a note (default: hi)" in text
    with pytest.raises(SystemExit):
        parser.parse_args(["--kind", "c"])


def test_pairs_flag_reads_key_values_whatever_the_annotation() -> None:
    parser = argparse.ArgumentParser()
    options = Options()
    param = Param("Cfg", "overrides", tuple[tuple[str, int], ...], ())
    options.add(parser, [param], {"overrides": Flag(names=("--env",), pairs=True)})
    args = parser.parse_args(["--env", "n_robots=3", "--env", "lengths=[1, 2]"])
    assert options.given(args, "Cfg") == {"overrides": {"n_robots": 3, "lengths": (1, 2)}}
    with pytest.raises(SystemExit):
        parser.parse_args(["--env", "no-equals-sign"])


def test_a_new_config_field_and_a_changed_default_appear_by_themselves(monkeypatch) -> None:
    cli = _agents_cli()
    from mrpp_agents.bc import train as train_module

    @dataclass(frozen=True)
    class TrainConfig(train_module.TrainConfig):
        epochs: int = 7  # a changed default
        warmup: int = 2  # a new field

    monkeypatch.setattr(train_module, "TrainConfig", TrainConfig)
    calls = []
    monkeypatch.setattr(train_module, "train", _recorder(train_module.train, calls))
    text = _help("train")
    assert re.search(r"--epochs N\s+training epochs \(default: 7\)", text)
    assert re.search(r"--warmup N\s+TrainConfig.warmup \(default: 2\)", text)
    assert cli.main(["train", "--model", "cnn", "--data", "d", "--out", "o", "--warmup", "5"]) == 0
    config = calls[0]["config"]
    assert isinstance(config, TrainConfig) and (config.epochs, config.warmup) == (7, 5)


def test_help_shows_defaults_help_and_choices_without_rst() -> None:
    cli = _agents_cli()
    from mrpp_agents.bc.config import TrainConfig
    from mrpp_agents.bench import TABLES
    from mrpp_agents.policies.pretrained import PRETRAINED

    for command in [c.name for c in cli.COMMANDS]:
        parser, _ = _parser(command)
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        cmd = sub.choices[command]
        text = cmd.format_help()
        assert "``" not in text and ":class:" not in text and ":func:" not in text, command
        for action in cmd._actions:
            assert action.help and action.help.strip(), (command, action.option_strings)
    train = _help("train")
    for f in dataclasses.fields(TrainConfig):
        flag = "--workers" if f.name == "num_workers" else "--" + f.name.replace("_", "-")
        default = ("on" if f.default else "off") if isinstance(f.default, bool) else f.default
        assert re.search(rf"{flag}\b[^\n]*\n?[^\n]*\(default: {default}\)", train), f.name
    assert ",".join(TABLES) in _help("bench")
    evaluate = " ".join(_help("evaluate").replace("-\n", "-").split())
    evaluate = re.sub(r"-\s+", "-", evaluate)  # argparse wraps lines at hyphens
    assert all(name in evaluate for name in PRETRAINED)
    assert "expert is never wrapped" in evaluate


def _doc_pages() -> list[Path]:
    """The README, the docs site's pages and the results' reports: every page whose
    commands are the contract."""
    return [
        ROOT / "README.md",
        *sorted((ROOT / "docs").rglob("*.md")),
        *sorted((ROOT / "results").glob("*/REPORT.md")),
        ROOT / "results" / "README.md",
    ]


def _shell_blocks(text: str) -> list[str]:
    """The bodies of the fenced blocks of ``text`` marked ``bash`` or ``sh``, or unmarked."""
    blocks, body, lang = [], None, ""
    for line in text.splitlines():
        if line.startswith("```"):
            if body is None:
                body, lang = [], line[3:].strip()
            else:
                if lang in ("bash", "sh", ""):
                    blocks.append("\n".join(body) + "\n")
                body = None
        elif body is not None:
            body.append(line)
    return blocks


def _readme_commands(pages: list[Path] | None = None) -> list[tuple[str, list[str]]]:
    """``(page, argv)`` of every ``mrpp ...`` line of a shell block of ``pages``
    (default: :func:`_doc_pages`)."""
    commands = []
    for page in pages or _doc_pages():
        for block in _shell_blocks(page.read_text()):
            for line in block.replace("\\\n", " ").splitlines():
                line = line.split("#")[0].strip()
                for part in line.split("&&"):
                    if part.split()[:1] == ["mrpp"]:
                        words = shlex.split(part)
                        commands.append((page.relative_to(ROOT).as_posix(), words[1:]))
    return commands


def test_every_readme_command_still_parses() -> None:
    """The commands of the README and the docs are the contract: every one parses with
    today's flags."""
    commands = _readme_commands()
    readme = [argv for page, argv in commands if page == "README.md"]
    assert len(readme) >= 10 and len(commands) >= 30, (len(readme), len(commands))
    documented = {argv[0] for _, argv in commands}
    assert documented >= {c.name for c in _agents_cli().COMMANDS} - {"demo"}, documented
    for page, argv in commands:
        parser, _ = _parser(argv[0])
        try:
            parser.parse_args(argv)
        except BaseException as error:  # a _UsageError or SystemExit
            raise AssertionError(f"{page}: mrpp {shlex.join(argv)}: {error}") from error


# ----------------------------------------------------------------- messages, exits


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["evaluate", "--policy", "expert", "--seed", "-1"], "argument --seed: evaluate.seed"),
        (["evaluate", "--policy", "expert", "--seed", "x"], "argument --seed: expected an int"),
        (["evaluate", "--policy", "nope"], "argument --policy: policy must be expert"),
        (["evaluate", "--policy", "expert", "--env", "n_robots=0"], "argument --env: EnvConfig"),
        (["evaluate", "--policy", "expert", "--maps", "0"], "argument --maps: evaluate.maps"),
        (["evaluate", "--policy", "expert", "--gif", "1"], "argument --gif"),
        (["train", "--model", "cnn", "--data", "d", "--out", "o", "--lr", "-1"], "--lr: Train"),
        (["demo", "--robots", "0"], "argument --robots: EnvConfig.n_robots must be"),
        (["demo", "--reward", "nope=1"], "argument --reward: RewardConfig has no field"),
        (["generate", "--dataset", "simple-grid", "--out", "x"], "--snapshots"),
        (["bench", "--only", "table9"], "argument --only: 'table9' is not one of"),
    ],
)
def test_bad_input_is_one_line_naming_the_option(argv, needle, capsys) -> None:
    cli = _agents_cli()
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mrpp: error: "), err
    assert needle in err[0]


def test_an_error_quoting_a_given_path_names_its_option(tmp_path, capsys) -> None:
    cli = _agents_cli()
    missing = tmp_path / "no-data-here"
    argv = ["train", "--model", "cnn", "--data", str(missing), "--out", str(tmp_path / "run")]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"mrpp: error: argument --data: {missing}")


def test_cuda_on_a_cpu_build_says_so(capsys) -> None:
    cli = _agents_cli()
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    assert cli.main(["evaluate", "--policy", "geognn-pretrained", "--device", "cuda"]) == 2
    err = capsys.readouterr().err
    assert "argument --device" in err and "CUDA is not available" in err
    assert "checkpoint" not in err


def test_bench_exit_status_follows_failed_cells_only(monkeypatch, capsys) -> None:
    cli = _agents_cli()
    import mrpp_agents.bench as bench

    cells = [
        {"key": "speed/env", "status": "ok", "target_met": False},
        {"key": "t", "status": "ok"},
    ]
    result = {"preset": "smoke", "cells": cells}
    monkeypatch.setattr(bench, "run_bench", _recorder(bench.run_bench, [], result))
    assert cli.main(["bench", "--preset", "smoke"]) == 0
    assert "1 speed targets not met" in capsys.readouterr().out
    cells.append({"key": "table1/x", "status": "failed"})
    assert cli.main(["bench"]) == 1
    assert "failed: table1/x" in capsys.readouterr().out


def test_bench_passes_only_what_is_given(monkeypatch) -> None:
    cli = _agents_cli()
    import mrpp_agents.bench as bench

    calls = []
    monkeypatch.setattr(bench, "run_bench", _recorder(bench.run_bench, calls, {"cells": []}))
    assert cli.main(["bench", "--only", "table1,speed", "--workers", "2"]) == 0
    assert calls == [{"only": ("table1", "speed"), "workers": 2, "progress": True}]


# --------------------------------------------------------------------- resume


def _fake_run(out: Path, training: dict) -> None:
    from mrpp_agents.runs.checkpoint import CHECKPOINT_FORMAT

    out.mkdir(parents=True)
    config = {"format": CHECKPOINT_FORMAT, "model": {}, "training": training}
    (out / "config.json").write_text(json.dumps(config))


def test_train_resume_passes_the_stored_settings_with_the_given_changes(
    tmp_path, monkeypatch
) -> None:
    cli = _agents_cli()
    from mrpp_agents.bc import train as train_module

    calls = []
    monkeypatch.setattr(train_module, "train", _recorder(train_module.train, calls))
    out = tmp_path / "run"
    stored = train_module.TrainConfig(epochs=3, iterations=5)
    _fake_run(out, dataclasses.asdict(stored))
    base = ["train", "--model", "cnn", "--data", "d", "--out", str(out), "--resume"]
    assert cli.main(base) == 0
    assert calls[-1]["config"] is None and calls[-1]["resume"] is True  # the stored one
    assert cli.main([*base, "--lr", "0.5"]) == 0
    assert calls[-1]["config"] == dataclasses.replace(stored, lr=0.5)
    assert cli.main(["train", "--model", "cnn", "--data", "d", "--out", str(out)]) == 0
    assert calls[-1]["config"] == train_module.TrainConfig()


def test_finetune_resume_passes_timesteps_and_given_changes(tmp_path, monkeypatch) -> None:
    cli = _agents_cli()
    pytest.importorskip("stable_baselines3")
    import importlib

    module = importlib.import_module("mrpp_agents.rl.finetune")
    calls = []

    def fake(init, out, config, resume=False, timesteps=None):
        calls.append((config, resume, timesteps))
        return {"out": str(out), "timesteps": 0, "baseline": None, "best": None, "final": None}

    monkeypatch.setattr(module, "finetune", fake)
    out = tmp_path / "ft"
    stored = module.FinetuneConfig(timesteps=64, n_envs=1)
    _fake_run(out, {"finetune": dataclasses.asdict(stored)})
    base = ["finetune", "--init", "geognn-pretrained", "--out", str(out), "--resume"]
    assert cli.main([*base, "--timesteps", "96"]) == 0
    assert calls[-1] == (None, True, 96)
    assert cli.main([*base, "--lr", "0.5"]) == 0
    assert calls[-1] == (dataclasses.replace(stored, learning_rate=0.5), True, None)
    new = ["finetune", "--init", "geognn-pretrained", "--out", str(tmp_path / "b")]
    assert cli.main([*new, "--train-encoder", "--value-hidden", "8,8", "--target-kl", "none"]) == 0
    config = calls[-1][0]
    assert (config.freeze_encoder, config.value_hidden, config.target_kl) == (False, (8, 8), None)
    assert config.n_epochs == module.FinetuneConfig.n_epochs  # not given: the default


def test_param_keys_name_the_config_field() -> None:
    assert Param("EnvConfig", "n_robots", int, 15).key == "EnvConfig.n_robots"
