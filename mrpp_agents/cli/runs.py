"""The ``mrpp`` commands that write resumable run directories: ``train`` (behaviour
cloning, :mod:`mrpp_agents.bc.train`), ``finetune`` (PPO, :mod:`mrpp_agents.rl.finetune`) and
``dagger`` (:mod:`mrpp_agents.dagger`), each a parser builder for
:data:`mrpp_agents.cli.AGENT_COMMANDS` with the spellings and help of its configuration's
options (:data:`TRAIN_FLAGS`, :data:`FINETUNE_FLAGS`, :data:`DAGGER_FLAGS`), and the
resume rule they share.

Resume (``train --resume``, ``finetune --resume``): with no settings given the stored
run's settings are used (``config=None``); settings given on the command line are
applied to the stored ones and passed, so the library can refuse a change it cannot
honour (``finetune`` does; ``train`` honours the contract of :func:`mrpp_agents.bc.train.train`).
``dagger --resume`` passes only the given settings (a mapping), which the library
compares with the stored run.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
from typing import Any

from mrpp_env.cli import Flag, Handler, Options, Param, dataclass_params, function_params

__all__ = [
    "DAGGER_FLAGS",
    "FINETUNE_FLAGS",
    "TRAIN_FLAGS",
    "build_dagger",
    "build_finetune",
    "build_train",
    "resume_config",
    "stored_settings",
]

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
    "augment": Flag(
        help="d4: each training snapshot turned by a seeded random symmetry of the square"
    ),
    "neighbours": Flag(
        metavar="KIND",
        help="own, or shuffled: open-loop control, each sender a robot of another world "
        "(edges kept)",
    ),
}
"""Spellings and help of :class:`mrpp_agents.bc.config.TrainConfig` options (new fields are
derived without an entry here)."""


def stored_settings(out: Any, cls: type, *keys: str) -> Any | None:
    """``cls`` rebuilt from ``config.json["training"][keys...]`` of run ``out`` (None if
    that cannot be read: the library then reports the real problem)."""
    from mrpp_agents.runs.checkpoint import read_run_config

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


def resume_config(cls: type, given: dict[str, Any], out: Any, *keys: str) -> Any | None:
    """The config to pass on ``--resume`` (see the module docstring)."""
    if not given:
        return None
    stored = stored_settings(out, cls, *keys)
    return dataclasses.replace(stored, **given) if stored is not None else cls(**given)


def build_train(parser: argparse.ArgumentParser, options: Options) -> Handler:
    from mrpp_agents.bc import train as train_module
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
    group = parser.add_argument_group("training settings (mrpp_agents.bc.config.TrainConfig)")
    options.add(group, dataclass_params(cls), TRAIN_FLAGS)

    def run(args: argparse.Namespace, options: Options) -> int:
        kwargs = options.given(args, "train")
        given = options.given(args, cls.__name__)
        resume = bool(kwargs.get("resume"))
        config = resume_config(cls, given, kwargs["out"]) if resume else cls(**given)
        result = train_module.train(**kwargs, config=config, progress=True)
        print(json.dumps(result, indent=2))
        return 0

    return run


# ------------------------------------------------------------------------ finetune

FINETUNE_FLAGS: dict[str, Flag] = {
    "timesteps": Flag(help="team steps in all (with --resume: a new total)"),
    "n_envs": Flag(help="teams per rollout"),
    "vec_env": Flag(help="step the teams in this process (dummy) or one process each"),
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
    "freeze_encoder": Flag(help="keep the CNN encoder fixed (on: only the GNN and head train)"),
    "value_hidden": Flag(help="critic MLP widths"),
    "critic_warmup": Flag(help="critic-only rollouts before the actor trains"),
    "temperature": Flag(help="PPO trains softmax(logits / T); the deployed argmax is the same"),
    "bc_kl": Flag(
        help="weight of KL(BC policy || policy) in the loss (0: off)",
        shown_default="1 with --advantages robot, 0 with team",
    ),
    "advantages": Flag(help="per-robot credit (RobotPPO) or the team reward (PPO)"),
    "shield_rollouts": Flag(
        help="roll out inside the safe execution that validation uses",
        shown_default="on with --advantages robot, off with team",
    ),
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


def build_finetune(parser: argparse.ArgumentParser, options: Options) -> Handler:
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
        "vec_env": finetune_module.VEC_ENVS,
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
            Param(cls.__name__, "freeze_encoder", bool, cls.freeze_encoder),
            Flag(
                names=("--train-encoder",),
                switch=False,
                help="train the CNN encoder too (the default; same as --freeze-encoder off)",
            ),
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
            config = resume_config(cls, given, kwargs["out"], "finetune")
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
    "augment": Flag(
        help="d4: each training snapshot of the aggregate turned by a seeded random "
        "symmetry of the square (give it to continue a run trained with it)"
    ),
}
"""Spellings and help of :class:`mrpp_agents.dagger.DaggerConfig` options."""


def build_dagger(parser: argparse.ArgumentParser, options: Options) -> Handler:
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
