"""The environment's own command line, and the option machinery every ``mrpp`` command uses.

Commands (``mrpp-env COMMAND`` or ``python -m mrpp_env.cli COMMAND``; the full ``mrpp``
script of :mod:`mrpp_agents.cli` has the same three, spelled the same)::

    demo            one episode of expert-driven robots: prints the metrics, writes a GIF
    generate        an expert data set (resumable: rerun the same command)
    dataset-stats   label / neighbour / distance report of a data set

This module never imports torch or :mod:`mrpp_agents`, so users of the environment alone
can run these commands.

The option machinery lives in :mod:`mrpp_env.cli.options` (options derived from
config dataclasses and function signatures) and :mod:`mrpp_env.cli.commands`
(sub-commands, parsing, exit status).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mrpp_env.cli.commands import (
    OPTIONAL_EXTRAS,
    Command,
    Handler,
    build_parser,
    run_cli,
)
from mrpp_env.cli.options import (
    Flag,
    Options,
    Param,
    dataclass_params,
    function_params,
)

__all__ = [
    "ENV_COMMANDS",
    "OPTIONAL_EXTRAS",
    "Command",
    "Flag",
    "Handler",
    "Options",
    "Param",
    "build_parser",
    "dataclass_params",
    "env_overrides_flag",
    "function_params",
    "main",
    "run_cli",
]

# ------------------------------------------------------------------- env's commands

DEMO_PARAMS: tuple[Param, ...] = (
    Param("demo", "seed", int, 0),
    Param("demo", "out", Path, Path("mrpp_demo.gif")),
)
"""The demo's own options (the episode seed and the GIF path) with their defaults."""

DEMO_DEFAULTS: dict[str, Any] = {"map_type": "complex"}
"""EnvConfig values of ``demo`` that differ from :class:`mrpp_env.EnvConfig`'s defaults."""

ENV_FLAGS: dict[str, Flag] = {
    "arena_size": Flag(help="side of the square arena, m"),
    "n_obstacles": Flag(names=("--obstacles", "--n-obstacles"), help="rectangular obstacles"),
    "obstacle_lengths": Flag(help="obstacle lengths drawn uniformly from, m"),
    "obstacle_width": Flag(help="obstacle width, m"),
    "map_type": Flag(help="obstacle angles: simple (0, pi/2, pi) or complex (uniform)"),
    "placement": Flag(help="starts: random in free space, or a compact grid"),
    "n_robots": Flag(names=("--robots", "--n-robots"), help="robots in the team"),
    "robot_radius": Flag(help="robot disc radius, m"),
    "placement_clearance": Flag(help="free space around starts and goals beyond the radius, m"),
    "grid_spacing": Flag(help="lattice spacing of grid placement, m"),
    "l_step": Flag(help="length of one move, m"),
    "goal_tolerance": Flag(help="distance to the goal that counts as reached, m"),
    "max_cycles": Flag(help="lifetime in steps"),
    "lidar_rays": Flag(help="lidar rays over 360 degrees"),
    "lidar_range": Flag(help="lidar range, m"),
    "r_fov": Flag(help="field-of-view radius of the local map, m"),
    "r_com": Flag(help="communication radius, m"),
    "local_map_size": Flag(help="local map cells per side"),
    "map_fov_arc": Flag(help="also draw the max-range FOV arc into map channel 0"),
    "planner": Flag(help="expert planner: exact visibility graph, or the paper's grid"),
    "planner_margin": Flag(help="expert's clearance beyond the robot radius, m"),
    "grid_resolution": Flag(help="cell size of the grid planner, m"),
    "expert_labels": Flag(help="compute the expert action of every robot each step"),
    "physics_substeps": Flag(help="pymunk substeps per step"),
    "settle_substeps": Flag(help="zero-velocity substeps that resolve contacts"),
    "physics_fast_path": Flag(help="skip pymunk in steps where no robot can touch anything"),
    "max_world_attempts": Flag(help="tries to draw a world with a valid placement"),
    "reward": Flag(help="RewardConfig weight KEY=VALUE, e.g. goal=5 (repeatable)"),
}
"""Spellings and help of :class:`mrpp_env.EnvConfig` options (the rest are derived)."""


def _build_demo(parser: argparse.ArgumentParser, options: Options) -> Handler:
    from mrpp_env.config import EnvConfig

    options.add(
        parser, DEMO_PARAMS, {"seed": Flag(help="episode seed"), "out": Flag(help="GIF path")}
    )
    group = parser.add_argument_group("environment (mrpp_env.EnvConfig fields)")
    env_params = [
        dataclasses.replace(p, default=DEMO_DEFAULTS.get(p.name, p.default))
        for p in dataclass_params(EnvConfig)
    ]
    options.add(group, env_params, ENV_FLAGS)

    def run(args: argparse.Namespace, options: Options) -> int:
        import mrpp_env

        demo = {p.name: p.default for p in DEMO_PARAMS} | options.given(args, "demo")
        config = EnvConfig().replace(**{**DEMO_DEFAULTS, **options.given(args, "EnvConfig")})
        env = mrpp_env.parallel_env(config, render_mode="rgb_array")
        metrics, path = mrpp_env.save_episode_gif(
            env, demo["out"], seed=demo["seed"], progress=True
        )
        print(json.dumps({"seed": demo["seed"], **metrics.as_dict()}, indent=2))
        print(f"wrote {path}")
        return 0

    return run


def env_overrides_flag() -> Flag:
    """The ``--env KEY=VALUE`` option: :class:`mrpp_env.EnvConfig` fields (repeatable)."""
    return Flag(
        names=("--env",),
        help="EnvConfig override KEY=VALUE, e.g. n_robots=8 (repeatable)",
        shown_default="the EnvConfig defaults",
    )


def _build_generate(parser: argparse.ArgumentParser, options: Options) -> Handler:
    from mrpp_env.datasets import generate as gen

    flags = {
        "dataset": Flag(choices=tuple(sorted(gen.DATASETS)), help="which data set"),
        "snapshots": Flag(help="team snapshots in all"),
        "out": Flag(help="output folder"),
        "seed": Flag(help="master seed (the output does not depend on --workers)"),
        "workers": Flag(help="processes"),
        "source": Flag(choices=gen.SOURCES, help="fresh placements, or expert rollouts"),
        "snapshots_per_world": Flag(help="snapshots drawn from each world"),
        "snapshots_per_shard": Flag(help="upper bound of snapshots per shard file"),
        "base_config": env_overrides_flag(),
        "resume": Flag(names=("--no-resume",), switch=False, help="regenerate every shard"),
        "progress": Flag(skip=True),
    }
    options.add(parser, function_params(gen.generate_dataset, "generate_dataset"), flags)

    def run(args: argparse.Namespace, options: Options) -> int:
        from mrpp_env.datasets import generate_dataset

        kwargs = options.given(args, "generate_dataset")
        summary = generate_dataset(**kwargs, progress=True)
        print("\n".join(summary.lines()))
        return 0

    return run


def _build_dataset_stats(parser: argparse.ArgumentParser, options: Options) -> Handler:
    from mrpp_env.datasets.stats import write_report

    options.add(
        parser,
        function_params(write_report, "dataset-stats"),
        {"root": Flag(positional=True, metavar="DIR", help="data set folder")},
    )

    def run(args: argparse.Namespace, options: Options) -> int:
        paths = write_report(**options.given(args, "dataset-stats"))
        print(paths[1].read_text(), end="")
        print("wrote " + ", ".join(str(p) for p in paths))
        return 0

    return run


ENV_COMMANDS: tuple[Command, ...] = (
    Command(
        "demo",
        "run one expert episode, print its metrics, write a GIF",
        _build_demo,
        "One episode of expert-driven robots on a generated world (complex map by\n"
        "default): prints the episode metrics as JSON and writes an animated GIF.",
    ),
    Command(
        "generate",
        "generate an expert data set (rerun the same command to resume)",
        _build_generate,
        "An expert data set of team snapshots, sharded and deterministic for a seed\n"
        "whatever --workers; rerun the same command to resume an interrupted run.",
    ),
    Command(
        "dataset-stats",
        "write stats.json/.md/.png of a data set",
        _build_dataset_stats,
        "Label, neighbour and distance statistics of a data set folder.",
    ),
)
"""The commands of the light package (also part of the full ``mrpp`` script)."""


def main(argv: Sequence[str] | None = None) -> int:
    """``mrpp-env``: the environment's commands only (no torch needed)."""
    return run_cli(
        "mrpp-env",
        ENV_COMMANDS,
        argv,
        "mrpp-geognn environment tools (no torch needed). The full command line, with\n"
        "train / evaluate / finetune / bench, is the mrpp script (python -m mrpp_agents.cli).",
    )
