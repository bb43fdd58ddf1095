"""Plug a policy of your own into the Policy protocol, make it safe, compare with the expert.

    python examples/plug_in_policy.py [--maps 3] [--map-type complex]

A :class:`mrpp_agents.policy.Policy` returns ``(9,)`` scores per live robot (higher is
better) and acts by argmax; being callable as ``policy(observations, infos)`` it runs
directly in ``mrpp_env.run_episode``. The one below only looks at each robot's ``goal``
vector: each move scores its cosine to the goal direction, so the ranking is graded and
the safety layer's "next most probable action" is the next closest direction.
:class:`mrpp_agents.safety.SafeSequentialPolicy` adds the paper's sequential action
generation (static obstacles from the lidar, index-priority teammate avoidance, local
loops). Every policy runs on the same seeded worlds, so the rows are paired comparisons.
"""

from __future__ import annotations

import argparse

import numpy as np

import mrpp_env
from mrpp_agents.policy import ExpertPolicy, Policy
from mrpp_agents.safety import RULES, SafeSequentialPolicy
from mrpp_env.geometry import ACTION_DIRECTIONS


class TowardGoal(Policy):
    """Score of move n = cos(angle between move n and the goal vector); stop scores 0."""

    def scores(self, observations, graph, infos):
        out = {}
        for agent, obs in observations.items():
            goal = np.asarray(obs["goal"], dtype=np.float64)  # (2,) metres, world frame
            out[agent] = ACTION_DIRECTIONS @ (goal / max(np.hypot(*goal), 1e-9))  # (9,)
        return out


def evaluate(policy: Policy, config: mrpp_env.EnvConfig, layouts) -> dict[str, float]:
    env = mrpp_env.parallel_env(config)
    rows = []
    for layout in layouts:
        policy.reset()  # run_episode does not know about policy state
        rows.append(mrpp_env.run_episode(env, policy, options={"layout": layout}))
    return {
        "success": float(np.mean([m.success_rate for m in rows])),
        "flowtime": float(np.nanmean([m.flowtime_increase_success for m in rows])),
        "collisions": float(np.mean([m.collisions_per_robot for m in rows])),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", type=int, default=3)
    parser.add_argument("--map-type", default="simple", choices=["simple", "complex"])
    args = parser.parse_args()
    config = mrpp_env.EnvConfig(map_type=args.map_type)
    rng = np.random.default_rng(0)
    layouts = [mrpp_env.generate_world(config, rng) for _ in range(args.maps)]

    safe = SafeSequentialPolicy(TowardGoal(), config)
    policies = {"expert": ExpertPolicy(), "toward-goal": TowardGoal(), "safe toward-goal": safe}
    print(f"{args.maps} {args.map_type} worlds, {config.n_robots} robots each")
    for name, policy in policies.items():
        m = evaluate(policy, config, layouts)
        print(
            f"{name:>16}: success {m['success']:.2f}  flowtime +{m['flowtime']:.1%}  "
            f"collisions/robot {m['collisions']:.2f}"
        )
    fired = ", ".join(f"{rule} {safe.stats[rule]}" for rule in RULES)
    print(f"safety rules fired over {safe.stats['decisions']} robot decisions: {fired}")


if __name__ == "__main__":
    main()
