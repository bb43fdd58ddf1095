"""Cost of one PPO update of :class:`mrpp_agents.rl.TeamGNNPolicy`, encoder frozen or not.

Command::

    python benchmarks/finetune_update_speed.py [--init geognn-pretrained] [--steps 128] [--repeats 2]

For each setting it builds PPO on one 15-robot :class:`mrpp_env.MRPPTeamEnv` (seed 0),
collects ``--steps`` team steps, then times ``model.train()`` alone (2 epochs of
minibatches of 64, no KL early stop). The settings alternate ``--repeats`` times, so
both see the same machine load. This is the measurement behind the "about 3x cheaper"
of ``freeze_encoder=True``.
"""

from __future__ import annotations

import argparse
import time

import mrpp_env
from mrpp_agents.policies.pretrained import PRETRAINED, pretrained_path
from mrpp_agents.rl.policy import TeamGNNPolicy, load_bc_weights
from mrpp_agents.runs.checkpoint import load_network


def update_seconds(init: str, steps: int, freeze: bool) -> float:
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    net = load_network(pretrained_path(init) if init in PRETRAINED else init)
    config = mrpp_env.EnvConfig(expert_labels=False)
    venv = DummyVecEnv([lambda: mrpp_env.MRPPTeamEnv(config)])
    model = PPO(
        TeamGNNPolicy,
        venv,
        n_steps=steps,
        batch_size=64,
        n_epochs=2,
        target_kl=None,
        seed=0,
        policy_kwargs={"net_config": net.config(), "freeze_encoder": freeze},
    )
    load_bc_weights(model.policy, net.state_dict())
    model.learn(steps)  # fills the rollout buffer (and runs one update)
    start = time.perf_counter()
    model.train()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--init", default="geognn-pretrained")
    parser.add_argument("--steps", type=int, default=128)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    times: dict[bool, list[float]] = {True: [], False: []}
    for _ in range(args.repeats):
        for freeze in (True, False):
            times[freeze].append(update_seconds(args.init, args.steps, freeze))
    frozen, full = min(times[True]), min(times[False])
    print(f"update of {args.steps} team steps x 2 epochs (best of {args.repeats}):")
    print(f"  freeze_encoder=True : {frozen:.2f} s")
    print(f"  freeze_encoder=False: {full:.2f} s  ({full / frozen:.1f}x)")


if __name__ == "__main__":
    main()
