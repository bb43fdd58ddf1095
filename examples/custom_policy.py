"""Plug in your own team policy and compare it with the expert on the same worlds.

    python examples/custom_policy.py [--maps 5] [--gif out/custom.gif]

A team policy is any callable ``policy(observations, infos) -> {agent: action}`` over the
live agents. The one below uses only what a robot observes: it heads along its
``goal`` vector, picks the 8-direction move closest to it whose lidar ray is clear for
one step, and stops when nothing is clear. Both policies run on the same seeded worlds
(``reset(options={"layout": ...})``), so the printed rows are paired comparisons.
"""

from __future__ import annotations

import argparse

import numpy as np

import mrpp_env
from mrpp_env.episode import expert_policy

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
    config = mrpp_env.EnvConfig(map_type="complex")
    rng = np.random.default_rng(123)
    layouts = [mrpp_env.generate_world(config, rng) for _ in range(args.maps)]
    for name, policy in (("expert", expert_policy), ("goal-seeking", goal_seeking_policy)):
        env = mrpp_env.parallel_env(config)
        rows = [mrpp_env.run_episode(env, policy, options={"layout": w}) for w in layouts]
        sr = np.mean([m.success_rate for m in rows])
        ft = np.nanmean([m.flowtime_increase_success for m in rows])
        col = np.mean([m.collisions_per_robot for m in rows])
        print(f"{name:>12}: success {sr:.2f}  flowtime +{ft:.1%}  collisions/robot {col:.2f}")
    if args.gif:
        env = mrpp_env.parallel_env(config, render_mode="rgb_array")
        _, path = mrpp_env.save_episode_gif(
            env, args.gif, goal_seeking_policy, options={"layout": layouts[0]}
        )
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
