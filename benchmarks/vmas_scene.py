"""The mrpp benchmark scene in VMAS alone: env-steps/s of one batch size.

Command (VMAS only, a few seconds)::

    python benchmarks/vmas_scene.py [--steps 100] [--num-envs 1] [--n-obstacles 40] [--seed 0]

The scene (:class:`mrpp_agents.bench.speed.vmas.MRPPScene`) is built on one generated
mrpp world with the mrpp starts; ``benchmarks/env_speed.py`` puts it beside the mrpp env.
"""

import argparse

import numpy as np

import mrpp_env
from mrpp_agents.bench.speed.vmas import time_vmas


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--num-envs", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--n-obstacles", type=int, default=40)
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    config = mrpp_env.EnvConfig(n_obstacles=args.n_obstacles)
    layout = mrpp_env.generate_world(config, np.random.default_rng(args.seed))
    r = time_vmas(layout.obstacles, layout.starts, args.num_envs, args.steps, args.seed)
    print(
        f"VMAS num_envs={r['num_envs']}: {r['env_steps_per_s']:.1f} env-steps/s "
        f"({r['ms_per_step_call']:.2f} ms/step call)"
    )


if __name__ == "__main__":
    main()
