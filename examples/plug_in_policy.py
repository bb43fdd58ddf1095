"""Plug a policy of your own into the Policy protocol, make it safe, compare with the expert.

    python examples/plug_in_policy.py [--maps 3] [--map-type complex] [--workers 2]
    mrpp evaluate --policy examples/plug_in_policy.py:TowardGoal --maps 20   # the CLI form

A :class:`mrpp_agents.policies.protocol.Policy` implements ``scores(observations, graph, infos) ->
{agent: (9,) scores}`` for the live robots (higher is better) and acts by argmax. The
one below only looks at each robot's ``goal`` vector: each move scores its cosine to the
goal direction, so the ranking is graded and the safety layer's "next most probable
action" is the next closest direction. :func:`mrpp_agents.evaluation.closed_loop.evaluate` runs it on
the evaluation's seeded worlds — the same worlds for every policy, so the rows are paired
comparisons — inside :class:`mrpp_agents.policies.safety.SafeSequentialPolicy` (the paper's
sequential action generation: static obstacles from the lidar, index-priority teammate
avoidance, local loops) unless ``safety=False``, and reports every metric with a 95 %
bootstrap interval over the worlds. Handing evaluate a ``SafeSequentialPolicy`` of our
own (it is not wrapped twice) lets us read how often each rule fired.
"""

from __future__ import annotations

import argparse

import numpy as np

from mrpp_agents.evaluation.closed_loop import evaluate
from mrpp_agents.policies.protocol import Policy
from mrpp_agents.policies.safety import RULES, SafeSequentialPolicy
from mrpp_env import EnvConfig
from mrpp_env.geometry import ACTION_DIRECTIONS


class TowardGoal(Policy):
    """Score of move n = cos(angle between move n and the goal vector); stop scores 0."""

    def scores(self, observations, graph, infos):
        out = {}
        for agent, obs in observations.items():
            goal = np.asarray(obs["goal"], dtype=np.float64)  # (2,) metres, world frame
            out[agent] = ACTION_DIRECTIONS @ (goal / max(np.hypot(*goal), 1e-9))  # (9,)
        return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", type=int, default=3)
    parser.add_argument("--map-type", default="simple", choices=["simple", "complex"])
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args()
    config = EnvConfig(map_type=args.map_type)
    safe = SafeSequentialPolicy(TowardGoal(), config)  # kept, to read its rule counts
    rows = {
        "expert": ("expert", True),  # the reference row: never wrapped (the output says so)
        "toward-goal": (TowardGoal(), False),
        "safe toward-goal": (safe, True),
    }
    print(f"{args.maps} {args.map_type} worlds, {config.n_robots} robots each, 95 % intervals")
    for name, (policy, safety) in rows.items():
        result = evaluate(
            policy,
            map_type=args.map_type,
            maps=args.maps,
            safety=safety,
            workers=args.workers if name != "safe toward-goal" else 1,  # its counts: here
            progress=False,
        )
        sr, ft, col = (
            result.summary[k]
            for k in ("success_rate", "flowtime_increase_success", "collisions_per_robot")
        )
        print(
            f"{name:>16}: success {sr['value']:.2f} [{sr['ci_low']:.2f}, {sr['ci_high']:.2f}]  "
            f"flowtime {ft['value']:+.1%} [{ft['ci_low']:+.1%}, {ft['ci_high']:+.1%}]  "
            f"collisions/robot {col['value']:.2f}"
        )
    fired = ", ".join(f"{rule} {safe.stats[rule]}" for rule in RULES)
    print(f"safety rules fired over {safe.stats['decisions']} robot decisions: {fired}")


if __name__ == "__main__":
    main()
