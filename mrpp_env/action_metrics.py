"""Open-loop metrics of predicted actions against the expert, with intervals over worlds.

Table I of the paper scores a policy by exact agreement with the expert's label. About
28 % of labels have a runner-up move whose geodesic cost is within 5 cm of the best (10 %
within 2 cm), so exact match alone is noisy; data sets therefore store the geodesic cost
of every action (:func:`mrpp_env.planner.expert_decisions`) and three metrics are
reported, pooled over every live robot of a split:

* ``accuracy`` — predicted action == expert label;
* ``accuracy_2cm`` — the predicted action's cost is within :data:`TIE_TOLERANCE` (2 cm)
  of the cost of the expert's label;
* ``regret_m`` — mean of ``max(0, cost[predicted] - cost[label])`` in metres.

Cost of an action: the geodesic length of the path it starts (``l_step + d`` after a
move). A colliding move is blocked by physics, so the robot spends the step in place: its
*effective* cost is that of stop (``l_step + d(p)``), not ``inf``. The expert's label is
the reference: it is the cheapest move, and stop is cheaper than every move only in a
local minimum of the 8-direction descent, where the expert keeps moving (regret is
clipped at 0 there).

Intervals: robots of one world are correlated, so the bootstrap resamples *worlds*
(:func:`bootstrap`), and :func:`paired_difference` compares two policies on the same
robots by resampling the same worlds for both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "METRICS",
    "TIE_TOLERANCE",
    "Predictions",
    "bootstrap",
    "paired_difference",
]

TIE_TOLERANCE = 0.02
"""Metres: a prediction within this much geodesic cost of the expert's choice counts as
a tie-aware hit."""

STOP = 8


@dataclass(frozen=True)
class Predictions:
    """One policy's actions for the live robots of a data-set split (R robots).

    Attributes:
        actions: (R,) int predicted actions 0..8.
        labels: (R,) int expert labels.
        costs: (R, 9) float geodesic cost of each action in metres (``inf`` = collides).
        worlds: (R,) int world id of each robot's snapshot (the bootstrap unit).
    """

    actions: np.ndarray
    labels: np.ndarray
    costs: np.ndarray
    worlds: np.ndarray

    def __post_init__(self) -> None:
        r = len(self.labels)
        for name, want in (("actions", (r,)), ("worlds", (r,)), ("costs", (r, 9))):
            got = np.shape(getattr(self, name))
            if got != want:
                raise ValueError(f"Predictions.{name} must have shape {want}, got {got}")

    def with_actions(self, actions: np.ndarray) -> Predictions:
        """The same robots with other predicted actions (another policy)."""
        return Predictions(np.asarray(actions), self.labels, self.costs, self.worlds)

    def per_robot(self) -> dict[str, np.ndarray]:
        """``{metric: (R,) float}``: hit (0/1) or regret of each robot."""
        rows = np.arange(len(self.labels))
        costs = np.asarray(self.costs, dtype=np.float64)
        effective = np.where(np.isinf(costs), costs[:, STOP : STOP + 1], costs)
        excess = effective[rows, self.actions] - effective[rows, self.labels]
        return {
            "accuracy": (np.asarray(self.actions) == np.asarray(self.labels)).astype(float),
            "accuracy_2cm": (excess <= TIE_TOLERANCE).astype(float),
            "regret_m": np.maximum(excess, 0.0),
        }


METRICS: tuple[str, ...] = ("accuracy", "accuracy_2cm", "regret_m")


def _world_sums(predictions: Predictions) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Robots per world and per-world sums of each metric, worlds in sorted id order."""
    _, world_index = np.unique(predictions.worlds, return_inverse=True)
    counts = np.bincount(world_index).astype(float)
    sums = {
        name: np.bincount(world_index, weights=values, minlength=len(counts))
        for name, values in predictions.per_robot().items()
    }
    return counts, sums


def _resample(counts, sums, samples: int, seed: int) -> dict[str, np.ndarray]:
    """Pooled value of each metric on ``samples`` resamples of the worlds (with
    replacement): (samples,) arrays."""
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, len(counts), size=(samples, len(counts)))
    mult = np.stack([np.bincount(p, minlength=len(counts)) for p in picks]).astype(float)
    total = mult @ counts
    return {name: (mult @ s) / np.maximum(total, 1e-300) for name, s in sums.items()}


def _interval(values: np.ndarray, level: float) -> tuple[float, float]:
    alpha = (1.0 - level) / 2.0
    lo, hi = np.quantile(values, [alpha, 1.0 - alpha])
    return float(lo), float(hi)


def bootstrap(
    predictions: Predictions, samples: int = 1000, level: float = 0.95, seed: int = 0
) -> dict[str, dict[str, float]]:
    """``{metric: {"value", "ci_low", "ci_high"}}``, percentile intervals over worlds."""
    counts, sums = _world_sums(predictions)
    values = {name: float(s.sum() / counts.sum()) for name, s in sums.items()}
    boot = _resample(counts, sums, samples, seed)
    out = {}
    for name in METRICS:
        lo, hi = _interval(boot[name], level)
        out[name] = {"value": values[name], "ci_low": lo, "ci_high": hi}
    return out


def paired_difference(
    baseline: Predictions,
    candidate: Predictions,
    samples: int = 1000,
    level: float = 0.95,
    seed: int = 0,
) -> dict[str, dict[str, float]]:
    """``candidate - baseline`` for every metric with a paired bootstrap interval.

    Both must score the same robots (same labels, costs and worlds, e.g. two policies on
    one test split, or one network with and without its edges): every resample draws the
    same worlds for both, so a world's shared difficulty cancels.

    Returns:
        ``{metric: {"value", "ci_low", "ci_high"}}`` of the difference.
    """
    if not (
        np.array_equal(baseline.labels, candidate.labels)
        and np.array_equal(baseline.worlds, candidate.worlds)
    ):
        raise ValueError("paired predictions must score the same robots (labels and worlds)")
    counts, base = _world_sums(baseline)
    _, cand = _world_sums(candidate)
    diff = {name: cand[name] - base[name] for name in METRICS}
    boot = _resample(counts, diff, samples, seed)
    out = {}
    for name in METRICS:
        lo, hi = _interval(boot[name], level)
        out[name] = {"value": float(diff[name].sum() / counts.sum()), "ci_low": lo, "ci_high": hi}
    return out
