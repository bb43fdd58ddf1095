"""Paired comparisons of two policies, and the per-cell artifacts they are computed from.

Artifacts (written into a cell's run directory, read by comparison cells):

* ``predictions-test.npz`` (and ``predictions-test-no-edges.npz``): the
  :class:`~mrpp_env.action_metrics.Predictions` of a policy on a data set's test split —
  every live robot, in split order, so two policies' files line up robot by robot.
* ``episodes.npz``: the per-map :class:`~mrpp_env.metrics.EpisodeRecord` arrays of a
  closed-loop evaluation (``M`` maps × ``N`` robots), map ``m`` being the same world for
  every policy evaluated with the same seed.

Differences (candidate − baseline), each with a 95 % percentile interval:

* :func:`open_loop_difference` — accuracy, accuracy within 2 cm and regret on the same
  test robots. With several training seeds per side it is a **two-level bootstrap**:
  each resample draws the seeds of each side (with replacement) and the test worlds
  (shared by both sides), so the interval covers both the training seed and the test
  sample. With one seed per side it is the paired bootstrap over worlds.
* :func:`closed_loop_difference` — success rate, all-robots-home rate, flowtime increase
  (over the robots each policy brought home, and over only the robots **both** brought
  home, so that a policy is not rewarded for failing hard cases), makespan and
  collisions per robot, resampling the same maps for both.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from mrpp_env import metrics as em
from mrpp_env.action_metrics import METRICS as OPEN_LOOP_METRICS
from mrpp_env.action_metrics import Predictions
from mrpp_env.metrics import EpisodeRecord

__all__ = [
    "CLOSED_LOOP_METRICS",
    "EPISODES_FILE",
    "OPEN_LOOP_METRICS",
    "PREDICTIONS_FILE",
    "PREDICTIONS_NO_EDGES_FILE",
    "closed_loop_difference",
    "load_episodes",
    "load_predictions",
    "open_loop_difference",
    "save_episodes",
    "save_predictions",
]

PREDICTIONS_FILE = "predictions-test.npz"
PREDICTIONS_NO_EDGES_FILE = "predictions-test-no-edges.npz"
EPISODES_FILE = "episodes.npz"
SAMPLES = 1000
LEVEL = 0.95

_PRED_FIELDS = ("actions", "labels", "costs", "worlds")
_EPISODE_FIELDS = ("reached", "path_length", "expert_length", "collisions", "reach_step")


# --------------------------------------------------------------------------- artifacts


def save_predictions(path: str | os.PathLike, predictions: Predictions) -> None:
    """Write ``predictions`` to ``path`` (an ``.npz`` of plain arrays, atomically)."""
    _save_npz(path, {f: np.asarray(getattr(predictions, f)) for f in _PRED_FIELDS})


def load_predictions(path: str | os.PathLike) -> Predictions:
    """The predictions saved at ``path`` (no pickled objects are read)."""
    with np.load(path, allow_pickle=False) as data:
        return Predictions(*(data[f] for f in _PRED_FIELDS))


def save_episodes(path: str | os.PathLike, records: Sequence[EpisodeRecord]) -> None:
    """Write the per-map records of one evaluation (equal team sizes) to ``path``."""
    arrays = {f: np.stack([getattr(r, f) for r in records]) for f in _EPISODE_FIELDS}
    arrays["steps"] = np.array([r.steps for r in records], dtype=np.int64)
    arrays["max_cycles"] = np.array([r.max_cycles for r in records], dtype=np.int64)
    arrays["policy_seconds"] = np.array([r.policy_seconds for r in records])
    arrays["decisions"] = np.array([r.decisions for r in records], dtype=np.int64)
    _save_npz(path, arrays)


def load_episodes(path: str | os.PathLike) -> list[EpisodeRecord]:
    """The per-map records saved at ``path``."""
    with np.load(path, allow_pickle=False) as d:
        return [
            EpisodeRecord(
                reached=d["reached"][m],
                path_length=d["path_length"][m],
                expert_length=d["expert_length"][m],
                collisions=d["collisions"][m],
                reach_step=d["reach_step"][m],
                steps=int(d["steps"][m]),
                max_cycles=int(d["max_cycles"][m]),
                policy_seconds=float(d["policy_seconds"][m]),
                decisions=int(d["decisions"][m]),
            )
            for m in range(len(d["steps"]))
        ]


def _save_npz(path: str | os.PathLike, arrays: dict[str, np.ndarray]) -> None:
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)


# --------------------------------------------------------------------------- open loop


def _interval(values: np.ndarray) -> tuple[float, float]:
    values = values[np.isfinite(values)]
    if not len(values):
        return float("nan"), float("nan")
    alpha = (1.0 - LEVEL) / 2.0
    lo, hi = np.quantile(values, [alpha, 1.0 - alpha])
    return float(lo), float(hi)


def _per_world(predictions: Predictions, worlds: np.ndarray) -> dict[str, np.ndarray]:
    """Per-world sums of each open-loop metric, worlds in the order of ``worlds``."""
    index = np.searchsorted(worlds, predictions.worlds)
    return {
        name: np.bincount(index, weights=values, minlength=len(worlds))
        for name, values in predictions.per_robot().items()
    }


def open_loop_difference(
    baseline: Sequence[Predictions],
    candidate: Sequence[Predictions],
    samples: int = SAMPLES,
    seed: int = 0,
) -> dict[str, dict[str, float]]:
    """``mean over candidate seeds − mean over baseline seeds`` of each open-loop metric,
    with the two-level bootstrap of the module docstring.

    Args:
        baseline, candidate: one :class:`Predictions` per training seed, all on the same
            robots (same labels and worlds).

    Returns:
        ``{metric: {"value", "ci_low", "ci_high"}}``.
    """
    if not baseline or not candidate:
        raise ValueError("open_loop_difference needs at least one seed per side")
    reference = baseline[0]
    for p in (*baseline, *candidate):
        if not (
            np.array_equal(p.labels, reference.labels)
            and np.array_equal(p.worlds, reference.worlds)
        ):
            raise ValueError("paired predictions must score the same robots (labels and worlds)")
    worlds, counts = np.unique(reference.worlds, return_counts=True)
    base = [_per_world(p, worlds) for p in baseline]
    cand = [_per_world(p, worlds) for p in candidate]
    rng = np.random.default_rng(seed)
    w_picks = rng.integers(0, len(worlds), size=(samples, len(worlds)))
    mult = np.stack([np.bincount(p, minlength=len(worlds)) for p in w_picks]).astype(float)
    b_seed = rng.integers(0, len(base), size=(samples, len(base)))
    c_seed = rng.integers(0, len(cand), size=(samples, len(cand)))
    out = {}
    for name in OPEN_LOOP_METRICS:
        b = np.stack([x[name] for x in base])  # (Sb, W)
        c = np.stack([x[name] for x in cand])
        value = c.mean(0).sum() / counts.sum() - b.mean(0).sum() / counts.sum()
        total = mult @ counts
        b_boot = np.einsum("sw,sw->s", mult, b[b_seed].mean(1)) / total
        c_boot = np.einsum("sw,sw->s", mult, c[c_seed].mean(1)) / total
        lo, hi = _interval(c_boot - b_boot)
        out[name] = {"value": float(value), "ci_low": lo, "ci_high": hi}
    return out


# --------------------------------------------------------------------------- closed loop


def _common_flowtime(a: Sequence[EpisodeRecord], b: Sequence[EpisodeRecord]) -> float:
    """Flowtime increase of ``a`` over the robots that both ``a`` and ``b`` brought home."""
    both = np.concatenate([x.reached & y.reached for x, y in zip(a, b)])
    if not both.any():
        return float("nan")
    return float(np.concatenate([x.increase for x in a])[both].mean())


CLOSED_LOOP_METRICS: dict[str, Callable[..., float]] = {
    "success_rate": em.success_rate,
    "all_success_rate": em.all_success_rate,
    "flowtime_increase_success": lambda r: em.flowtime_increase(r, "success"),
    "makespan": em.makespan,
    "collisions_per_robot": em.collisions_per_robot,
}
"""Closed-loop metrics of a paired comparison (plus ``flowtime_increase_common``)."""


def closed_loop_difference(
    baseline: Sequence[EpisodeRecord],
    candidate: Sequence[EpisodeRecord],
    samples: int = SAMPLES,
    seed: int = 0,
) -> dict[str, dict[str, float]]:
    """``candidate − baseline`` of :data:`CLOSED_LOOP_METRICS` and of
    ``flowtime_increase_common`` (FT over the robots both brought home), resampling the
    same maps for both; ``baseline[m]`` and ``candidate[m]`` must be the same world."""
    if len(baseline) != len(candidate) or not baseline:
        raise ValueError(
            f"paired episodes must be non-empty and of equal length, got {len(baseline)} "
            f"and {len(candidate)}"
        )
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, len(baseline), size=(samples, len(baseline)))
    out = {}
    for name, fn in CLOSED_LOOP_METRICS.items():
        value = fn(candidate) - fn(baseline)
        boot = np.array(
            [fn([candidate[i] for i in row]) - fn([baseline[i] for i in row]) for row in picks]
        )
        lo, hi = _interval(boot)
        out[name] = {"value": float(value), "ci_low": lo, "ci_high": hi}

    def common(b, c):
        return _common_flowtime(c, b) - _common_flowtime(b, c)

    boot = np.array(
        [common([baseline[i] for i in row], [candidate[i] for i in row]) for row in picks]
    )
    lo, hi = _interval(boot)
    out["flowtime_increase_common"] = {
        "value": float(common(baseline, candidate)),
        "ci_low": lo,
        "ci_high": hi,
    }
    return out
