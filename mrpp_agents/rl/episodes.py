"""``episodes.csv``: one row per finished training episode of a fine-tuning run.

SB3's ``rollout/ep_rew_mean`` is the mean return of the *last 100 episodes to finish*:
it mixes worlds, and early in a run it holds only the few episodes that have finished
(short ones first). This log keeps every episode with the team env it ran in and its
ordinal there: each team env
draws its worlds from its own generator (seed ``seed + k``), independently of the
policy, so episode ``j`` of env ``k`` is the *same world* in two runs of the same seed,
and two arms can be compared per world (``benchmarks/rl_return_control.py``).

Columns: ``timesteps`` (team steps when the episode ended), ``env``, ``episode`` (the
ordinal within that env since the run started or resumed; a resume reseeds the envs,
so ordinals restart and ``resumed`` counts the resumes), ``return`` (team return),
``length`` (steps), ``success_rate`` (fraction of robots home), ``all_home`` (1 if every
robot arrived).
"""

from __future__ import annotations

import csv
from pathlib import Path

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
    """Appends a row to ``path`` (:data:`EPISODE_COLUMNS`) for every finished episode;
    ``resumed`` is the number of resumes before this segment of the run."""

    def __init__(self, path: Path, resumed: int = 0) -> None:
        super().__init__()
        self.path, self.resumed = Path(path), int(resumed)
        self._ordinal: list[int] = []
        self._rows: list[dict] = []

    def _on_training_start(self) -> None:
        self._ordinal = [0] * self.training_env.num_envs
        if not self.path.is_file():
            with self.path.open("w", newline="") as f:
                csv.writer(f).writerow(EPISODE_COLUMNS)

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

    def _on_rollout_end(self) -> None:
        self._flush()

    def _on_training_end(self) -> None:
        self._flush()

    def _flush(self) -> None:
        if not self._rows:
            return
        with self.path.open("a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=EPISODE_COLUMNS)
            writer.writerows(self._rows)
        self._rows = []
