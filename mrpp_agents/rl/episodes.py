"""``episodes.csv``: one row per finished training episode of a fine-tuning run.

SB3's ``rollout/ep_rew_mean`` is the mean return of the *last 100 episodes to finish*:
it mixes worlds, and early in a run it holds only the few episodes that have finished
(short ones first). This log keeps every episode with the team env it ran in and its
ordinal there: each team env
draws its worlds from its own generator (seed ``seed + k``), independently of the
policy, so episode ``j`` of env ``k`` is the *same world* in two runs of the same seed,
and two arms can be compared per world (``benchmarks/rl_return_control.py``).

**Why the training return "fell"** (the first release's README: ≈ 172 → 126–145 in every
run). Measured with ``benchmarks/rl_return_control.py`` (``results/rl_control/``,
``geognn-pretrained``, 6,144 team steps, seeds 0 and 1, each learning arm against a
frozen control, ``learning_rate=1e-12``, on the same worlds):

* It is the curve, not the learning. SB3's first ``ep_rew_mean`` is the mean of the
  first four episodes, one world per team env (seeds ``seed … seed + 3``; every earlier
  run used seed 0, so all started on the same four worlds). A team's return is mostly
  its world: ≈ 220–240 when every robot arrives, ≈ 90–100 for a time-out. The frozen
  control's curve moves as much as the learner's: 120.4 → 99.3 (learner → 103.7) at
  seed 0, 116.8 → 111.6 (learner → 110.1) at seed 1, and inside the safe execution
  248.9 → 272.6 for the frozen policy at seed 1, i.e. up. Per world, learner − control
  over the second half of the run: +2.8 [−11.7, +16.6] and −2.9 [−21.0, +15.5] (raw
  rollouts), +1.5 [−4.1, +6.9] and +2.0 [−4.3, +8.4] (shielded): no effect of learning
  on the return either way at this budget (PPO's approximate KL per update stays at
  0.001–0.011, 10 actor updates).
* What the return does show: the raw sampled actions are a much worse system than the
  one deployed. The same frozen policy inside the safe execution returns 273–277
  instead of 99–112 per episode, brings 90–91 % of the robots home instead of 83 %, and
  every robot in 32–33 % of training episodes instead of 7–10 %; the shield replaces 19–29 % of the sampled actions (static rule), 11–18 %
  (loops) and 1–4 % (dynamic). Raw rollouts thus spend PPO's signal on collisions that
  evaluation never lets happen: the reason for ``shield_rollouts``
  (:mod:`mrpp_agents.rl.shield`).

Columns: ``timesteps`` (team steps when the episode ended), ``env``, ``episode`` (the
ordinal within that env since the run started or resumed; a resume reseeds the envs,
so ordinals restart and ``resumed`` counts the resumes), ``return`` (team return),
``length`` (steps), ``success_rate`` (fraction of robots home), ``all_home`` (1 if every
robot arrived).
"""

from __future__ import annotations

from stable_baselines3.common.callbacks import BaseCallback

EPISODES_FILE = "episodes.csv"
EPISODE_COLUMNS: tuple[str, ...] = (
    "timesteps",
    "resumed",
    "env",
    "episode",
    "return",
    "length",
    "success_rate",
    "all_home",
)


class EpisodeLog(BaseCallback):
    """Collects a row (:data:`EPISODE_COLUMNS`) for every finished episode; ``resumed``
    is the number of resumes before this segment of the run.

    It writes nothing itself: the rows wait (:meth:`take`) for the next validation,
    which commits them with ``last.pt`` and then appends them to ``episodes.csv``
    (:meth:`mrpp_agents.runs.rundir.RunDir.commit`), so the log never runs ahead of the
    checkpoint and a resume cuts it back to ``last.pt``'s step.
    """

    def __init__(self, resumed: int = 0) -> None:
        super().__init__()
        self.resumed = int(resumed)
        self._ordinal: list[int] = []
        self._rows: list[dict] = []

    def _on_training_start(self) -> None:
        self._ordinal = [0] * self.training_env.num_envs

    def _on_step(self) -> bool:
        for k, (done, info) in enumerate(zip(self.locals["dones"], self.locals["infos"])):
            episode = info.get("episode")
            if not done or episode is None:
                continue
            self._rows.append(
                {
                    "timesteps": self.num_timesteps,
                    "resumed": self.resumed,
                    "env": k,
                    "episode": self._ordinal[k],
                    "return": round(float(episode["r"]), 6),
                    "length": int(episode["l"]),
                    "success_rate": float(info.get("success_rate", float("nan"))),
                    "all_home": int(bool(info.get("is_success", False))),
                }
            )
            self._ordinal[k] += 1
        return True

    def take(self) -> list[dict]:
        """The rows collected since the last call (and forget them)."""
        rows, self._rows = self._rows, []
        return rows
