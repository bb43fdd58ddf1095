"""Success rate of the expert-driven team versus the planner's inflation margin.

Command::

    python benchmarks/expert_success.py [--seeds 12] [--margins 0.02 0.05 0.1 0.15]

For each margin it runs ``seeds`` × {simple, complex} × {30, 40 obstacles} episodes of 15
robots following ``infos["expert_action"]`` (placement "grid" on odd seeds, "random" on
even ones; world seeds 2000, 2001, ...) and prints the fraction of goals reached within
``max_cycles``. This is the measurement behind the default ``planner_margin`` of
:class:`mrpp_env.EnvConfig`.
"""

from __future__ import annotations

import argparse

from tqdm import tqdm

import mrpp_env


def success_rate(margin: float, seeds: int) -> float:
    reached = total = 0
    cases = [(s, m, n) for s in range(seeds) for m in ("simple", "complex") for n in (30, 40)]
    for seed, map_type, n_obstacles in tqdm(cases, desc=f"margin {margin}", leave=False):
        env = mrpp_env.parallel_env(
            map_type=map_type,
            placement="grid" if seed % 2 else "random",
            n_obstacles=n_obstacles,
            planner_margin=margin,
        )
        metrics = mrpp_env.run_episode(env, seed=2000 + seed)
        reached += round(metrics.success_rate * metrics.n_robots)
        total += metrics.n_robots
    return reached / total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=12)
    parser.add_argument("--margins", type=float, nargs="+", default=[0.02, 0.05, 0.1, 0.15])
    args = parser.parse_args()
    print("| planner_margin (m) | goals reached |")
    print("|---|---|")
    for margin in args.margins:
        print(f"| {margin:g} | {success_rate(margin, args.seeds):.1%} |", flush=True)


if __name__ == "__main__":
    main()
