"""Closed-loop metrics of DESIGN.md §7, pooled over episodes, with bootstrap intervals.

An :class:`EpisodeRecord` keeps the raw per-robot outcome of one episode; every metric
is a function of a sequence of records (one per map):

* ``success_rate`` (SR) — robots that reached their goal within ``max_cycles`` / all
  robots, pooled over maps.
* ``flowtime_increase(records, "success")`` (FT, the default) — mean over the robots
  that reached their goal of ``(l − l_expert) / l_expert``, ``l`` the path length
  travelled and ``l_expert`` the expert's start→goal geodesic; ``"all"`` takes the mean
  over every robot (a failed robot counts the path it drove, usually an
  underestimate of its cost). The paper does not say which robots enter its mean, so
  both are reported.
* ``all_success_rate`` (CSR) — maps on which every robot reached its goal / maps.
* ``collisions_per_robot`` — robot-steps with ``collided`` / robots.
* ``makespan`` — mean over maps of the step at which the last robot arrived
  (``max_cycles`` on maps where some robot failed).
* ``revisit_rate`` — per robot, the share of its steps that were *revisits* (it moved
  and ended within ``l_step / 2`` of where it was 2 to ``revisit_window`` steps before:
  :class:`~mrpp_env.config.RewardConfig`'s measure, :func:`mrpp_env.rewards.revisited`),
  mean over the robots of all maps; wandering and oscillation show up here, beside SR
  (NaN for records that do not hold revisit counts, such as older saved reports).
* ``decision_latency_ms`` — wall time of the policy call per team step, and per robot
  decision (``"robot"``).

:func:`bootstrap_ci` resamples maps with replacement (maps are the independent unit:
robots of one map are correlated) and returns the percentile interval.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class EpisodeRecord:
    """Raw outcome of one episode (N robots).

    Attributes:
        reached: (N,) bool goal reached within the lifetime.
        path_length: (N,) float metres travelled.
        expert_length: (N,) float expert start→goal geodesic, metres.
        collisions: (N,) int steps with ``collided``.
        reach_step: (N,) int step at which the goal was reached, -1 if never.
        steps: env steps of the episode.
        max_cycles: the lifetime.
        policy_seconds: total wall time spent in the policy.
        decisions: robot decisions taken (sum over steps of live robots).
        revisits: (N,) int steps of each robot that were revisits (module docstring),
            or None when not recorded.
        robot_steps: (N,) int steps each robot took (while live), or None.
        execution: what the execution layer reported for the episode (the closed-loop
            evaluation sets it to
            :meth:`mrpp_agents.policies.safety.SafeSequentialPolicy.end_episode`'s report:
            hold and deadlock counts); None when there is none.
    """

    reached: np.ndarray
    path_length: np.ndarray
    expert_length: np.ndarray
    collisions: np.ndarray
    reach_step: np.ndarray
    steps: int
    max_cycles: int
    policy_seconds: float = 0.0
    decisions: int = 0
    revisits: np.ndarray | None = None
    robot_steps: np.ndarray | None = None
    execution: dict | None = None

    @property
    def n_robots(self) -> int:
        return len(self.reached)

    @property
    def revisit_rate(self) -> np.ndarray:
        """(N,) share of each robot's steps that were revisits (NaN for a robot that
        took no step, or all NaN when not recorded)."""
        if self.revisits is None or self.robot_steps is None:
            return np.full(self.n_robots, np.nan)
        steps = np.asarray(self.robot_steps, dtype=np.float64)
        return np.where(steps > 0, np.asarray(self.revisits) / np.maximum(steps, 1.0), np.nan)

    @property
    def increase(self) -> np.ndarray:
        """(N,) relative path-length increase over the expert."""
        return (self.path_length - self.expert_length) / np.maximum(self.expert_length, 1e-9)

    @property
    def makespan(self) -> int:
        return int(self.reach_step.max()) if self.reached.all() else self.max_cycles


def _cat(records: Sequence[EpisodeRecord], field: str) -> np.ndarray:
    return np.concatenate([np.asarray(getattr(r, field)) for r in records])


def success_rate(records: Sequence[EpisodeRecord]) -> float:
    return float(_cat(records, "reached").mean())


def flowtime_increase(records: Sequence[EpisodeRecord], which: str = "success") -> float:
    """Mean relative path-length increase; ``which`` is "success" or "all"."""
    if which not in ("success", "all"):
        raise ValueError(f"which must be 'success' or 'all', got {which!r}")
    increase = np.concatenate([r.increase for r in records])
    if which == "success":
        increase = increase[_cat(records, "reached")]
    return float(increase.mean()) if len(increase) else float("nan")


def all_success_rate(records: Sequence[EpisodeRecord]) -> float:
    return float(np.mean([r.reached.all() for r in records]))


def collisions_per_robot(records: Sequence[EpisodeRecord]) -> float:
    return float(_cat(records, "collisions").sum() / sum(r.n_robots for r in records))


def makespan(records: Sequence[EpisodeRecord]) -> float:
    return float(np.mean([r.makespan for r in records]))


def revisit_rate(records: Sequence[EpisodeRecord]) -> float:
    """Mean over the robots of all maps of :attr:`EpisodeRecord.revisit_rate` (robots
    that took no step left out; NaN when no record holds revisit counts)."""
    rates = np.concatenate([r.revisit_rate for r in records]) if records else np.array([])
    rates = rates[np.isfinite(rates)]
    return float(rates.mean()) if len(rates) else float("nan")


def count_revisits(trajectory: Sequence[np.ndarray], step: float, window: int) -> int:
    """Steps of ``trajectory`` (positions, the start first, metres) that were revisits
    (:func:`mrpp_env.rewards.revisited` of every prefix)."""
    from mrpp_env.rewards import revisited

    return sum(revisited(list(trajectory[: k + 1]), step, window) for k in range(len(trajectory)))


def decision_latency_ms(records: Sequence[EpisodeRecord], per: str = "step") -> float:
    """Policy wall time per team step (``per="step"``) or per robot decision."""
    seconds = sum(r.policy_seconds for r in records)
    count = sum(r.steps for r in records) if per == "step" else sum(r.decisions for r in records)
    return 1e3 * seconds / count if count else float("nan")


METRICS: dict[str, Callable[[Sequence[EpisodeRecord]], float]] = {
    "success_rate": success_rate,
    "flowtime_increase_success": lambda r: flowtime_increase(r, "success"),
    "flowtime_increase_all": lambda r: flowtime_increase(r, "all"),
    "all_success_rate": all_success_rate,
    "collisions_per_robot": collisions_per_robot,
    "makespan": makespan,
    "revisit_rate": revisit_rate,
    "decision_latency_ms_step": lambda r: decision_latency_ms(r, "step"),
    "decision_latency_ms_robot": lambda r: decision_latency_ms(r, "robot"),
}
"""Every metric by name (what :func:`summarize` reports)."""


def bootstrap_ci(
    records: Sequence[EpisodeRecord],
    metric: Callable[[Sequence[EpisodeRecord]], float],
    samples: int = 1000,
    level: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile bootstrap interval of ``metric`` over maps (seeded, deterministic)."""
    if not records:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, len(records), size=(samples, len(records)))
    values = np.array([metric([records[i] for i in row]) for row in picks])
    return percentile_interval(values, level)


def percentile_interval(values: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """Central ``level`` interval of the finite bootstrap ``values`` (NaNs if none)."""
    values = values[np.isfinite(values)]
    if not len(values):
        return float("nan"), float("nan")
    alpha = (1 - level) / 2
    lo, hi = np.quantile(values, [alpha, 1 - alpha])
    return float(lo), float(hi)


def paired_bootstrap_ci(
    baseline: Sequence[EpisodeRecord],
    candidate: Sequence[EpisodeRecord],
    metric: Callable[[Sequence[EpisodeRecord]], float],
    samples: int = 1000,
    level: float = 0.95,
    seed: int = 0,
) -> tuple[float, float, float]:
    """``metric(candidate) - metric(baseline)`` and its paired percentile bootstrap interval.

    ``baseline[m]`` and ``candidate[m]`` must be episodes on the same world ``m`` (e.g. two
    :func:`mrpp_agents.evaluation.closed_loop.evaluate` runs with the same seed and map type); every
    resample draws the same maps for both, so the shared difficulty of a world cancels
    and the interval is much tighter than the two separate intervals suggest.

    Returns:
        ``(difference, ci_low, ci_high)``.
    """
    if len(baseline) != len(candidate):
        raise ValueError(
            f"paired records must have equal length, got {len(baseline)} and {len(candidate)}"
        )
    diff = metric(candidate) - metric(baseline)
    if not baseline:
        return diff, float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, len(baseline), size=(samples, len(baseline)))
    values = np.array(
        [metric([candidate[i] for i in row]) - metric([baseline[i] for i in row]) for row in picks]
    )
    return (float(diff), *percentile_interval(values, level))


def summarize(
    records: Sequence[EpisodeRecord], samples: int = 1000, seed: int = 0
) -> dict[str, dict[str, float]]:
    """``{metric: {"value", "ci_low", "ci_high"}}`` for every metric of :data:`METRICS`."""
    out = {}
    for name, fn in METRICS.items():
        lo, hi = bootstrap_ci(records, fn, samples=samples, seed=seed)
        out[name] = {"value": fn(records), "ci_low": lo, "ci_high": hi}
    return out
