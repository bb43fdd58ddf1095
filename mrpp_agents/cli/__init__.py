"""The ``mrpp`` command line (``mrpp COMMAND --help`` for each command's options).

Commands::

    demo / generate / dataset-stats   the environment's commands (mrpp_env.cli)
    train      behaviour cloning of a policy on a data set (mrpp_agents.bc.train)
    export     ONNX models of the per-robot stages of a trained network (mrpp_agents.export)
    evaluate   closed-loop evaluation on seeded worlds, with intervals (mrpp_agents.evaluation.closed_loop)
    finetune   PPO fine-tuning of a BC policy (mrpp_agents.rl.finetune)
    dagger     DAgger from a BC policy with the online expert (mrpp_agents.dagger)
    bench      the paper's tables (mrpp_agents.bench)

Every option of a configuration (``TrainConfig``, ``FinetuneConfig``, ``EnvConfig``) or
of a library function's parameter is derived from its field or parameter
(:mod:`mrpp_env.cli` explains how): the defaults live in the code that uses them,
``--help`` shows them, and an option that is not given is not passed. The command
functions (below and in :mod:`mrpp_agents.cli.runs`) only turn the parsed options into
one library call and print its result.

Modules: this module builds ``evaluate``, ``export`` and ``bench`` and holds
:data:`AGENT_COMMANDS` and :func:`main`; the commands that write resumable run
directories (``train``, ``finetune``, ``dagger``), their option tables and the resume
rule (``--resume``: only the settings given on the command line change the stored run's)
are :mod:`mrpp_agents.cli.runs`' (``TRAIN_FLAGS``, ``FINETUNE_FLAGS`` and
``DAGGER_FLAGS`` live there).

Exit status: 0 success, 2 bad input (one line ``mrpp: error: ...`` naming the option and
the value), 1 a missing optional dependency (one line naming the pip extra) or a real
failure; ``bench`` exits 1 when a planned cell failed in this run or its record has
status "failed" (a missed speed target is not a failure), and 2 when another ``mrpp
bench`` holds the ``--out`` folder (:mod:`mrpp_agents.bench.lock`).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from mrpp_agents.cli.runs import (
    build_dagger,
    build_finetune,
    build_train,
)
from mrpp_env.cli import (
    ENV_COMMANDS,
    Command,
    Flag,
    Handler,
    Options,
    env_overrides_flag,
    function_params,
    run_cli,
)

__all__ = [
    "AGENT_COMMANDS",
    "COMMANDS",
    "DESCRIPTION",
    "OMP_WAIT_POLICY",
    "SAFETY_HELP",
    "main",
]

SAFETY_HELP = (
    "run the policy inside the paper's safe sequential execution; the expert is never "
    "wrapped (it is the reference row and plans without its teammates, so it can "
    "collide): the output and evaluation.json say whether it was applied"
)

# ------------------------------------------------------------------------ evaluate


def _build_evaluate(parser: argparse.ArgumentParser, options: Options) -> Handler:
    from mrpp_agents.evaluation import closed_loop as evaluate_module
    from mrpp_agents.policies.registry import policy_forms
    from mrpp_env.config import MAP_TYPES

    flags = {
        "policy": Flag(
            help=f"what to run: {policy_forms()} (a Policy, Policy class, factory or team "
            "function; see the README). FILE.py:ATTR imports and runs FILE.py, and "
            "MODULE:ATTR imports MODULE, in this process and in every worker: use only "
            "files you trust",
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
        from mrpp_agents.evaluation import closed_loop as evaluate_module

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
        "out": Flag(
            help="folder for the ONNX stages and manifest.json: new, empty or an earlier "
            "export (written only if the check passes)",
            metavar="DIR",
        ),
        "atol": Flag(help="largest accepted logit difference from the network (finite, >= 0)"),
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
        # a cell that failed in this run counts even if the folder holds another record
        # of it now
        failed = [c["key"] for c in cells if c.get("status") == "failed"]
        failed += [k for k in results.get("run", {}).get("failed", ()) if k not in failed]
        # a planned cell whose record does not prove itself is in "unreadable", not "cells"
        listed = {c["key"] for c in results["cells"]}
        failed += sorted(k for k in planned - listed if k not in failed)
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
        build_train,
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
        build_finetune,
        "PPO fine-tuning (stable-baselines3) of a behaviour-cloned policy; the result is a\n"
        "run directory that mrpp evaluate --policy DIR loads. --resume continues it.",
    ),
    Command(
        "dagger",
        "closed-loop imitation of the online expert from a BC policy (resumable)",
        build_dagger,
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
:class:`mrpp_agents.bc.config.TrainConfig` ``threads``)."""


def main(argv: Sequence[str] | None = None) -> int:
    """The ``mrpp`` script (sets :data:`OMP_WAIT_POLICY` unless the variable is set)."""
    os.environ.setdefault("OMP_WAIT_POLICY", OMP_WAIT_POLICY)
    return run_cli("mrpp", COMMANDS, argv, DESCRIPTION)


if __name__ == "__main__":
    raise SystemExit(main())
