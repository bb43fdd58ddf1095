"""The env speed benchmark with the VMAS comparison: :mod:`mrpp_agents.bench.speed.env_measure` (the env, its
lidar and its expert on one core, no torch) plus the same scene in VMAS
(:mod:`.vmas`) when ``vmas`` is installed.

Command (about a minute on a 2-core machine, half of it VMAS)::

    python benchmarks/env_speed.py [--steps 2000] [--seed 0] [--skip-vmas] [--json OUT]

VMAS runs on the generated world of the largest obstacle count (40 by default) with the
mrpp starts, ``--vmas-steps`` single-env step calls and ``--vmas-batched-steps`` calls
of 32 batched envs. Figures, targets and details: :mod:`mrpp_agents.bench.speed.env_measure`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from mrpp_agents.bench.speed.env_measure import (
    EnvSpeedSettings,
    env_figures,
    env_parser,
    run_env_cli,
    settings_from_args,
)

VMAS_BATCH = 32
"""Batched VMAS environments per step call."""

figures = env_figures
"""Headline figures of this benchmark's details (:func:`mrpp_agents.bench.speed.env_measure.env_figures`)."""


def add_vmas(details: dict[str, Any], single_steps: int, batched_steps: int, seed: int) -> None:
    """Add the VMAS block to env benchmark ``details`` (or say why it was skipped)."""
    import numpy as np

    from mrpp_env.world import generate_world

    try:
        from mrpp_agents.bench.speed.vmas import measure_vmas
    except ImportError as error:
        details["meta"]["vmas_skipped"] = str(error)
        return
    n_obs = max(int(n) for n in details["mrpp"])
    settings = EnvSpeedSettings(seed=seed, obstacle_counts=(n_obs,))
    layout = generate_world(settings.config(n_obs, False), np.random.default_rng(seed))
    print(
        f"VMAS, {n_obs} obstacles: {single_steps} single and {batched_steps} batched "
        "step calls ...",
        flush=True,
    )
    vmas = measure_vmas(
        layout.obstacles, layout.starts, single_steps, batched_steps, VMAS_BATCH, seed
    )
    vmas["mrpp_obstacles"] = n_obs
    rate = details["mrpp"][str(n_obs)]["labels_off"]["env_steps_per_s"]
    vmas["ratio_single"] = rate / vmas["single"]["env_steps_per_s"]
    vmas["ratio_batched"] = rate / vmas["batched"]["env_steps_per_s"]
    details["vmas"] = vmas


def main(argv: Sequence[str] | None = None, prog: str | None = None) -> int:
    """Exit 0 whether or not the targets are met; 2 on bad arguments."""
    parser = env_parser("Single-core speed of mrpp_env and of the same scene in VMAS.", prog)
    parser.add_argument("--vmas-steps", type=int, default=200, help="VMAS single-env steps")
    parser.add_argument(
        "--vmas-batched-steps",
        type=int,
        default=20,
        help=f"VMAS step calls with num_envs={VMAS_BATCH} (each counts {VMAS_BATCH} env-steps)",
    )
    args = parser.parse_args(argv)
    for flag in ("vmas_steps", "vmas_batched_steps"):
        if getattr(args, flag) < 1:
            parser.error(f"--{flag.replace('_', '-')} must be >= 1, got {getattr(args, flag)}")

    def extend(details: dict[str, Any]) -> None:
        if args.skip_vmas:
            details["meta"]["vmas_skipped"] = "--skip-vmas"
        else:
            add_vmas(details, args.vmas_steps, args.vmas_batched_steps, args.seed)

    try:
        settings = settings_from_args(args)
    except ValueError as error:
        parser.error(str(error))
    run_env_cli(settings, args.json, args.profile, extend)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(prog="python -m mrpp_agents.bench.speed.env"))
