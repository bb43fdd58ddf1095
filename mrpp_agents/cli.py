"""The ``mrpp`` command line (``mrpp COMMAND --help`` for each command's options).

Commands::

    demo / generate / dataset-stats   the environment's commands (mrpp_env.cli)
    train      behaviour cloning of a policy on a data set (mrpp_agents.train)
    export     ONNX models of the per-robot stages of a trained network (mrpp_agents.export)
    evaluate   closed-loop evaluation on seeded worlds, with intervals (mrpp_agents.evaluate)
    finetune   PPO fine-tuning of a BC policy (mrpp_agents.rl.finetune)
    dagger     DAgger from a BC policy with the online expert (mrpp_agents.dagger)
    bench      the paper's tables (mrpp_agents.bench)

Every option of a configuration (``TrainConfig``, ``FinetuneConfig``, ``EnvConfig``) or
of a library function's parameter is derived from its field or parameter
(:mod:`mrpp_env.cli` explains how): the defaults live in the code that uses them,
``--help`` shows them, and an option that is not given is not passed. The command
functions below only turn the parsed options into one library call and print its result.

Resume (``train --resume``, ``finetune --resume``): with no settings given the stored
run's settings are used (``config=None``); settings given on the command line are
applied to the stored ones and passed, so the library can refuse a change it cannot
honour (``finetune`` does; ``train`` honours the contract of :func:`mrpp_agents.train.train`).

Exit status: 0 success, 2 bad input (one line ``mrpp: error: ...`` naming the option and
the value), 1 a missing optional dependency (one line naming the pip extra) or a real
failure; ``bench`` exits 1 when a cell's record has status "failed" (a missed speed
target is not a failure).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mrpp_env.cli import (
    ENV_COMMANDS,
    Command,
    Flag,
    Handler,
    Options,
    Param,
    dataclass_params,
    env_overrides_flag,
    function_params,
    run_cli,
)

SAFETY_HELP = (
    "run the policy inside the paper's safe sequential execution; the expert is never "
    "wrapped (it is the reference row and plans without its teammates, so it can "
    "collide): the output and evaluation.json say whether it was applied"
)

# --------------------------------------------------------------------------- train

TRAIN_FLAGS: dict[str, Flag] = {
    "epochs": Flag(help="training epochs"),
    "iterations": Flag(help="batches per epoch"),
    "batch_size": Flag(help="team snapshots per batch"),
    "lr": Flag(help="Adam learning rate"),
    "weight_decay": Flag(help="Adam weight decay"),
    "seed": Flag(help="seed of the weights and the data order"),
    "num_workers": Flag(names=("--workers", "--num-workers"), help="DataLoader worker processes"),
    "device": Flag(help="cpu or cuda[:i]"),
    "channels_last": Flag(help="channels-last encoder (less precise BN)"),
    "threads": Flag(help="torch threads (0: torch's); 1 is fastest when busy"),
    "compile": Flag(help="torch.compile the network"),
    "amp": Flag(help="autocast (CUDA float16, CPU bfloat16)"),
}
"""Spellings and help of :class:`mrpp_agents.train.TrainConfig` options (new fields are
derived without an entry here)."""


def _stored_settings(out: Any, cls: type, *keys: str) -> Any | None:
    """``cls`` rebuilt from ``config.json["training"][keys...]`` of run ``out`` (None if
    that cannot be read: the library then reports the real problem)."""
    from mrpp_agents.checkpoint import read_run_config

    try:
        data = read_run_config(out)["training"]
        for key in keys:
            data = data[key]
        names = {f.name for f in dataclasses.fields(cls)}
        if hasattr(cls, "from_json"):
            return cls.from_json({k: v for k, v in data.items() if k in names})
        return cls(**{k: v for k, v in data.items() if k in names})
    except (KeyError, TypeError, ValueError, OSError):
        return None


def _resume_config(cls: type, given: dict[str, Any], out: Any, *keys: str) -> Any | None:
    """The config to pass on ``--resume`` (see the module docstring)."""
    if not given:
        return None
    stored = _stored_settings(out, cls, *keys)
    return dataclasses.replace(stored, **given) if stored is not None else cls(**given)


def _build_train(parser: argparse.ArgumentParser, options: Options) -> Handler:
    from mrpp_agents import train as train_module
    from mrpp_agents.nn import NETWORKS

    flags = {
        "model": Flag(choices=NETWORKS, help="network"),
        "data": Flag(help="data set folder (mrpp generate)", metavar="DIR"),
        "out": Flag(help="run directory", metavar="DIR"),
        "hops": Flag(help="interaction layers"),
        "model_options": Flag(
            names=("--option",),
            pairs=True,
            help="model option KEY=VALUE, e.g. edge_basis=rbf (repeatable)",
            shown_default="none",
        ),
        "resume": Flag(switch=True, help="continue the run in --out"),
        "config": Flag(skip=True),
        "progress": Flag(skip=True),
    }
    cls = train_module.TrainConfig
    options.add(parser, function_params(train_module.train, "train"), flags)
    group = parser.add_argument_group("training settings (mrpp_agents.train.TrainConfig)")
    options.add(group, dataclass_params(cls), TRAIN_FLAGS)

    def run(args: argparse.Namespace, options: Options) -> int:
        kwargs = options.given(args, "train")
        given = options.given(args, cls.__name__)
        resume = bool(kwargs.get("resume"))
        config = _resume_config(cls, given, kwargs["out"]) if resume else cls(**given)
        result = train_module.train(**kwargs, config=config, progress=True)
        print(json.dumps(result, indent=2))
        return 0

    return run


# ------------------------------------------------------------------------ evaluate


def _build_evaluate(parser: argparse.ArgumentParser, options: Options) -> Handler:
    from mrpp_agents import evaluate as evaluate_module
    from mrpp_agents.registry import policy_forms
    from mrpp_env.config import MAP_TYPES

    flags = {
        "policy": Flag(
            help=f"what to run: {policy_forms()} (a Policy, Policy class, factory or team "
            "function; see the README)",
            metavar="POLICY",
        ),
        "map_type": Flag(choices=MAP_TYPES, help="obstacle angles of the worlds"),
        "maps": Flag(help="worlds (the same for every policy of a seed)"),
        "seed": Flag(help="evaluation seed; its worlds are never training worlds"),
        "safety": Flag(help=SAFETY_HELP),
        "workers": Flag(help="processes (results do not depend on it)"),
        "gif": Flag(help="write GIFs of the first N maps into --out"),
        "out": Flag(help="folder for evaluation.json (and the GIFs)", metavar="DIR"),
        "base_config": env_overrides_flag(),
        "device": Flag(help="where a trained network runs: cpu or cuda[:i]"),
        "threads": Flag(
            help="torch threads per process (more threads slow a team step down on a "
            "busy machine; use --workers for more cores)"
        ),
        "expert_labels": Flag(
            help="compute expert labels into infos: on, off, or none = only for "
            "policies that read them",
            shown_default="none",
        ),
        "progress": Flag(skip=True),
    }
    options.add(parser, function_params(evaluate_module.evaluate, "evaluate"), flags)

    def run(args: argparse.Namespace, options: Options) -> int:
        from mrpp_agents import evaluate as evaluate_module

        kwargs = options.given(args, "evaluate")
        result = evaluate_module.evaluate(**kwargs, progress=True)
        print(result.table())
        if "out" in kwargs:
            print(f"wrote {Path(kwargs['out']) / 'evaluation.json'}")
        return 0

    return run


# ------------------------------------------------------------------------ export


def _build_export(parser: argparse.ArgumentParser, options: Options) -> Handler:
    from mrpp_agents import export as export_module

    flags = {
        "policy": Flag(help="run directory (mrpp train / finetune) or pretrained name"),
        "out": Flag(help="folder for the ONNX stages and manifest.json", metavar="DIR"),
        "atol": Flag(help="largest accepted logit difference from the network"),
    }
    options.add(parser, function_params(export_module.export_policy, "export"), flags)

    def run(args: argparse.Namespace, options: Options) -> int:
        from mrpp_agents import export as export_module

        try:
            result = export_module.export_policy(**options.given(args, "export"))
        except export_module.ExportError as error:
            print(f"mrpp: error: {error}", file=sys.stderr)
            return 1
        print(
            f"wrote {len(result.files)} files to {result.folder}: {', '.join(result.files)}; "
            f"onnxruntime vs the network: largest logit difference {result.max_abs_diff:.2g}, "
            f"error {result.error:.2g} ({result.robots_checked} robots)"
        )
        return 0

    return run


# ------------------------------------------------------------------------ finetune

FINETUNE_FLAGS: dict[str, Flag] = {
    "timesteps": Flag(help="team steps in all (with --resume: a new total)"),
    "n_envs": Flag(help="teams per rollout"),
    "n_steps": Flag(help="steps per team per rollout"),
    "batch_size": Flag(help="team steps per minibatch"),
    "n_epochs": Flag(names=("--epochs", "--n-epochs"), help="PPO epochs per rollout"),
    "learning_rate": Flag(names=("--lr", "--learning-rate"), help="Adam learning rate"),
    "gamma": Flag(help="discount"),
    "gae_lambda": Flag(help="GAE lambda"),
    "clip_range": Flag(help="PPO clip range"),
    "ent_coef": Flag(help="entropy bonus"),
    "vf_coef": Flag(help="value loss weight"),
    "max_grad_norm": Flag(help="gradient clipping norm"),
    "target_kl": Flag(help="early stop of an update at this KL (none: never)"),
    "freeze_encoder": Flag(help="keep the CNN encoder fixed (see also --train-encoder)"),
    "value_hidden": Flag(help="critic MLP widths"),
    "critic_warmup": Flag(help="critic-only rollouts before the actor trains"),
    "advantages": Flag(help="per-robot credit (RobotPPO) or the team reward (PPO)"),
    "map_type": Flag(help="obstacle angles of the training worlds"),
    "team_reward": Flag(help="how robot rewards make the team reward"),
    "env_overrides": Flag(
        names=("--env",),
        pairs=True,
        help="EnvConfig override KEY=VALUE, e.g. n_robots=8 (repeatable)",
        shown_default="none",
    ),
    "eval_every": Flag(help="team steps between validations"),
    "eval_maps": Flag(help="validation worlds"),
    "eval_seed": Flag(help="validation worlds' seed (evaluate's default is 0)"),
    "safety": Flag(help="validate inside the safe sequential execution"),
    "seed": Flag(help="seed of the run"),
    "device": Flag(help="cpu or cuda[:i]"),
    "channels_last": Flag(
        help="encoder in channels-last layout (faster CPU convolutions; CPU BatchNorm less "
        "precise, ~1e-4)"
    ),
    "threads": Flag(
        help="torch threads of the run (0: torch's default); 1 is fastest on a busy machine"
    ),
    "compile": Flag(help="torch.compile the network (slow first step)"),
    "amp": Flag(help="autocast: float16 on CUDA, bfloat16 on CPU (changes the numerics)"),
}
"""Spellings and help of ``FinetuneConfig`` options (new fields are derived)."""


def _finetune_module():
    # the module, not the function ``mrpp_agents.rl.finetune`` that shadows its name
    return importlib.import_module("mrpp_agents.rl.finetune")


def _build_finetune(parser: argparse.ArgumentParser, options: Options) -> Handler:
    from mrpp_env.config import MAP_TYPES
    from mrpp_env.team_env import TEAM_REWARDS

    finetune_module = _finetune_module()

    flags = {
        "init": Flag(help="BC run directory or pretrained name to start from", metavar="RUN"),
        "out": Flag(help="output run directory", metavar="DIR"),
        "resume": Flag(switch=True, help="continue the run in --out"),
        "config": Flag(skip=True),
        "timesteps": Flag(skip=True),  # FinetuneConfig.timesteps' --timesteps (also on resume)
        "progress": Flag(skip=True),
    }
    options.add(parser, function_params(finetune_module.finetune, "finetune"), flags)
    group = parser.add_argument_group("fine-tuning settings (mrpp_agents.rl.FinetuneConfig)")
    cls = finetune_module.FinetuneConfig
    choices = {
        "advantages": finetune_module.ADVANTAGES,
        "team_reward": TEAM_REWARDS,
        "map_type": MAP_TYPES,
    }
    flags = {
        name: dataclasses.replace(flag, choices=choices.get(name, flag.choices))
        for name, flag in FINETUNE_FLAGS.items()
    }
    options.add(group, dataclass_params(cls), flags)
    if any(p.name == "freeze_encoder" for p in dataclass_params(cls)):
        options.add_param(
            group,
            Param(cls.__name__, "freeze_encoder", bool, True),
            Flag(names=("--train-encoder",), switch=False, help="also train the CNN encoder"),
        )
    options.alias_owner("EnvConfig", "--env")

    def run(args: argparse.Namespace, options: Options) -> int:
        finetune_module = _finetune_module()  # looked up per call (tests patch it)
        kwargs = options.given(args, "finetune")
        given = options.given(args, cls.__name__)
        resume = bool(kwargs.get("resume"))
        timesteps = None
        if resume:
            timesteps = given.pop("timesteps", None)
            config = _resume_config(cls, given, kwargs["out"], "finetune")
        else:
            config = cls(**given)
        result = finetune_module.finetune(
            kwargs["init"], kwargs["out"], config, resume=resume, timesteps=timesteps
        )
        keys = ("success_rate", "flowtime_increase_success", "timesteps")
        rows = {
            name: {k: result[name][k] for k in keys} if result[name] else None
            for name in ("baseline", "best", "final")
        }
        print(
            json.dumps({"out": result["out"], "timesteps": result["timesteps"], **rows}, indent=2)
        )
        return 0

    return run


# -------------------------------------------------------------------------- dagger

DAGGER_FLAGS: dict[str, Flag] = {
    "rounds": Flag(help="DAgger rounds (with --resume: a new total)"),
    "episodes_per_round": Flag(help="episodes collected per round (fresh training worlds)"),
    "beta": Flag(
        help="probability of the expert's action per robot and step: a number in "
        "[0, 1], exp:P (P**k in round k) or B1,B2,... (last one kept)"
    ),
    "safety": Flag(
        help="collect and validate inside the safe sequential execution (on: what "
        "is deployed) or with the network alone (off)"
    ),
    "steps_per_round": Flag(help="Adam steps on the aggregate per round (continued training)"),
    "batch_size": Flag(help="team snapshots per batch"),
    "lr": Flag(help="Adam learning rate"),
    "weight_decay": Flag(help="Adam weight decay"),
    "val_maps": Flag(help="closed-loop validation worlds per round"),
    "val_seed": Flag(help="validation worlds' seed (evaluate's test seed is 0)"),
    "workers": Flag(help="validation processes (results do not depend on it)"),
    "seed": Flag(help="seed of the collection worlds, the expert mixing and the data order"),
    "num_workers": Flag(names=("--loader-workers",), help="DataLoader worker processes"),
    "device": Flag(help="cpu or cuda[:i]"),
}
"""Spellings and help of :class:`mrpp_agents.dagger.DaggerConfig` options."""


def _build_dagger(parser: argparse.ArgumentParser, options: Options) -> Handler:
    from mrpp_agents import dagger as dagger_module

    flags = {
        "init": Flag(help="BC run directory or pretrained name to start from", metavar="RUN"),
        "data": Flag(help="the expert data set the init was trained on", metavar="DIR"),
        "out": Flag(help="output run directory", metavar="DIR"),
        "resume": Flag(switch=True, help="continue the run in --out after its last round"),
        "config": Flag(skip=True),
        "progress": Flag(skip=True),
    }
    options.add(parser, function_params(dagger_module.dagger, "dagger"), flags)
    cls = dagger_module.DaggerConfig
    group = parser.add_argument_group("DAgger settings (mrpp_agents.dagger.DaggerConfig)")
    options.add(group, dataclass_params(cls), DAGGER_FLAGS)

    def run(args: argparse.Namespace, options: Options) -> int:
        from mrpp_agents import dagger as dagger_module

        kwargs = options.given(args, "dagger")
        given = options.given(args, cls.__name__)
        resume = bool(kwargs.get("resume"))
        # resume: only the given settings are passed (a mapping), so the library compares
        # exactly those with the stored run and refuses a change it cannot honour
        config = (given or None) if resume else cls(**given)
        result = dagger_module.dagger(**kwargs, config=config, progress=True)
        keys = ("round", "aggregate_snapshots", "val_accuracy", "val_success_rate")
        rows = {name: {k: result[name][k] for k in keys} for name in ("init", "best", "final")}
        print(json.dumps({"out": result["out"], "rounds": result["rounds"], **rows}, indent=2))
        return 0

    return run


# --------------------------------------------------------------------------- bench


def _build_bench(parser: argparse.ArgumentParser, options: Options) -> Handler:
    from mrpp_agents import bench

    flags = {
        "preset": Flag(choices=tuple(bench.PRESETS), help="which preset (see bench/presets.py)"),
        "only": Flag(
            choices=bench.TABLES,
            help=f"comma-separated tables to run, among {','.join(bench.TABLES)}",
        ),
        "backend": Flag(choices=("local", "ray"), help="run cells in local processes or on Ray"),
        "ray_address": Flag(help="Ray cluster address (none: a local Ray instance)"),
        "out": Flag(help="output folder", shown_default="bench/PRESET", metavar="DIR"),
        "workers": Flag(help="local processes per stage"),
        "progress": Flag(skip=True),
    }
    options.add(parser, function_params(bench.run_bench, "run_bench"), flags)

    def run(args: argparse.Namespace, options: Options) -> int:
        from mrpp_agents import bench

        kwargs = options.given(args, "run_bench")
        results = bench.run_bench(**kwargs, progress=True)
        # the report holds every finished cell of the folder; the exit status and the
        # summary are about the cells this run planned
        planned = set(results.get("run", {}).get("keys", ()))
        cells = [c for c in results["cells"] if not planned or c["key"] in planned]
        failed = [c["key"] for c in cells if c.get("status") == "failed"]
        missed = [c["key"] for c in cells if c.get("target_met") is False]
        out = kwargs.get("out") or Path("bench") / results.get("preset", "smoke")
        print(
            f"{len(cells)} cells, {len(failed)} failed, {len(missed)} speed targets not met; "
            f"wrote {out}/results.json, tables.md"
        )
        for key in failed:
            print(f"  failed: {key}")
        for key in missed:
            print(f"  target not met: {key}")
        return 1 if failed else 0

    return run


AGENT_COMMANDS: tuple[Command, ...] = (
    Command(
        "train",
        "behaviour cloning of a policy on a data set (resumable)",
        _build_train,
        "Behaviour cloning of a network on an expert data set into a run directory\n"
        "(best.pt, last.pt, metrics.csv, test_metrics.json); --resume continues it.",
    ),
    Command(
        "evaluate",
        "closed-loop evaluation on seeded worlds, with 95% intervals",
        _build_evaluate,
        "Runs a policy on the same seeded worlds as every other policy of that seed and\n"
        "reports success rate, flowtime increase, collisions, makespan and latency,\n"
        "each with a 95% bootstrap interval over maps.",
    ),
    Command(
        "finetune",
        "PPO fine-tuning of a BC policy (resumable)",
        _build_finetune,
        "PPO fine-tuning (stable-baselines3) of a behaviour-cloned policy; the result is a\n"
        "run directory that mrpp evaluate --policy DIR loads. --resume continues it.",
    ),
    Command(
        "dagger",
        "closed-loop imitation of the online expert from a BC policy (resumable)",
        _build_dagger,
        "DAgger: each round rolls out the current policy (mixed with the expert by --beta)\n"
        "on fresh training worlds, labels the visited states with the expert, adds them\n"
        "to the data and trains on the aggregate (OUT/rounds.csv, best.pt, data/round-*).",
    ),
    Command(
        "export",
        "ONNX models of the stages one robot runs (needs the onnx extra)",
        _build_export,
        "Writes ONNX models of a trained network's per-robot stages (encode its map;\n"
        "each hop: send, and receive from the neighbours' messages and (r, theta);\n"
        "decide) and checks them against the network with onnxruntime.",
    ),
    Command(
        "bench",
        "regenerate the paper's tables (resumable)",
        _build_bench,
        "Runs the cells of a preset (data sets, Table I and III training, Table II\n"
        "evaluation, speed) and writes results.json, tables.md and plots. A finished cell\n"
        "is skipped on the next run. Exit status 1 only when a cell failed.",
    ),
)
"""The torch-side commands."""

COMMANDS: tuple[Command, ...] = (*ENV_COMMANDS, *AGENT_COMMANDS)

DESCRIPTION = (
    "mrpp-geognn: learned multi-robot path planning with GNNs. Each command's --help\n"
    "lists its options with their defaults."
)


OMP_WAIT_POLICY = "PASSIVE"
"""What :func:`main` sets ``OMP_WAIT_POLICY`` to when it is unset (before torch loads
OpenMP): idle OpenMP threads sleep instead of spinning, which on a machine shared with
other busy processes made a two-thread CNN training step ~1.5-2.5x faster (measured with
``benchmarks/policy_speed.py``'s set-up; one thread was faster still, see
:class:`mrpp_agents.train.TrainConfig` ``threads``)."""


def main(argv: Sequence[str] | None = None) -> int:
    """The ``mrpp`` script (sets :data:`OMP_WAIT_POLICY` unless the variable is set)."""
    os.environ.setdefault("OMP_WAIT_POLICY", OMP_WAIT_POLICY)
    return run_cli("mrpp", COMMANDS, argv, DESCRIPTION)


if __name__ == "__main__":
    raise SystemExit(main())
