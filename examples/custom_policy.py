"""Plug in your own team function and compare it with the expert on the same worlds.

    python examples/custom_policy.py [--maps 5] [--gif out/custom.gif]
    mrpp evaluate --policy examples/custom_policy.py:goal_seeking_policy --safety off --maps 5

A team policy is any callable ``policy(observations, infos) -> {agent: action}`` over the
live agents (the form :func:`mrpp_env.run_episode` takes). The one below uses only what a
robot observes: it heads along its ``goal`` vector, picks the 8-direction move closest
to it whose lidar ray is clear for one step, and stops when nothing is clear.
:func:`mrpp_agents.evaluation.closed_loop.evaluate` takes such a function as it is; both policies run
on the evaluation's seeded worlds, so the printed rows are paired comparisons, each with
a 95 % bootstrap interval over the worlds. The function does its own obstacle check, so
it runs without the safety layer here (``safety=False``).
"""

from __future__ import annotations

import argparse

import numpy as np

import mrpp_env
from mrpp_agents.evaluation.closed_loop import evaluate
from mrpp_agents.evaluation.worlds import evaluation_layouts

CLEARANCE = 0.5 + 0.2 + 0.1  # one step + robot radius + margin, metres


def goal_seeking_policy(observations, infos):
    actions = {}
    for agent, obs in observations.items():
        lidar = obs["lidar"]  # (360,) metres, ray k at k degrees from +x
        bearing = np.degrees(np.arctan2(obs["goal"][1], obs["goal"][0]))
        moves = np.argsort(np.abs((np.arange(8) * 45 - bearing + 180) % 360 - 180))
        clear = [m for m in moves if lidar[(m * 45 + np.arange(-20, 21)) % 360].min() > CLEARANCE]
        actions[agent] = int(clear[0]) if clear else mrpp_env.STOP_ACTION
    return actions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", type=int, default=5)
    parser.add_argument("--gif", default=None, help="also write the first custom episode")
    args = parser.parse_args()
    for name, policy in (("expert", "expert"), ("goal-seeking", goal_seeking_policy)):
        result = evaluate(policy, map_type="complex", maps=args.maps, safety=False, progress=False)
        sr, ft, col = (
            result.summary[k]
            for k in ("success_rate", "flowtime_increase_success", "collisions_per_robot")
        )
        print(
            f"{name:>12}: success {sr['value']:.2f} [{sr['ci_low']:.2f}, {sr['ci_high']:.2f}]  "
            f"flowtime {ft['value']:+.1%}  collisions/robot {col['value']:.2f}"
        )
    if args.gif:
        config = mrpp_env.EnvConfig(map_type="complex", expert_labels=False)
        env = mrpp_env.parallel_env(config, render_mode="rgb_array")
        layout = evaluation_layouts(config, 1)[0]
        _, path = mrpp_env.save_episode_gif(
            env, args.gif, goal_seeking_policy, options={"layout": layout}
        )
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
