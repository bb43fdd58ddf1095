"""The two-level bootstrap of every paired comparison: training seeds and test worlds.

A comparison has a *baseline* and a *candidate* side, each with ``S`` training seeds
(``S ≥ 1``; one network per seed) evaluated on the **same** ``W`` test worlds. One
resample (:func:`draw`) is, in this order from ``numpy.random.default_rng(seed)``:

1. ``W`` worlds drawn with replacement from the ``W`` test worlds — one draw, **shared by
   both sides** (so a world's difficulty cancels in the difference);
2. ``S_baseline`` baseline seeds drawn with replacement from the baseline's seeds;
3. ``S_candidate`` candidate seeds drawn with replacement from the candidate's seeds.

The resample's statistic is ``mean over the drawn candidate seeds of metric(seed, drawn
worlds) − mean over the drawn baseline seeds of metric(seed, drawn worlds)``, where
``metric(seed, drawn worlds)`` is the plain metric computed on the data set made of the
drawn worlds' records (a world drawn twice counts twice) of that one seed — so a ratio
metric is a ratio of pooled sums over the drawn worlds, per seed, and only then averaged
over seeds. The interval is the central ``LEVEL`` percentile interval of the finite
resample values (a resample whose metric is undefined, e.g. a flowtime over zero
arrived robots, is dropped).

With one seed per side steps 2 and 3 always pick seed 0 (they still consume the
generator, after step 1), so the result is the paired bootstrap over worlds of
:func:`mrpp_env.metrics.paired_bootstrap_ci` with the same ``seed``, value for value.

The seed draws make the interval cover the spread between training runs as well as the
test sample. Its known biases: with few seeds the seed spread is underestimated (a
bootstrap of ``S`` values has ``(S − 1) / S`` of their variance), and resampling both
levels counts the world × seed interaction twice, so it leans conservative where that
dominates. Measured (``tests/mrpp_agents/bench/test_bootstrap.py``): 5 seeds per side on
40 worlds, 200 repeats, the interval covered the true difference in 96.5 % of them; the
world-only bootstrap of the seed means in 68.5 %.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mrpp_env.metrics import percentile_interval

__all__ = [
    "LEVEL",
    "SAMPLES",
    "Draws",
    "draw",
    "percentile_interval",
    "seed_mean",
    "two_level_interval",
]

SAMPLES = 1000
LEVEL = 0.95


@dataclass(frozen=True)
class Draws:
    """The random draws of ``B`` resamples (see the module docstring).

    Attributes:
        worlds: (B, W) int, row ``b`` = the indices of the worlds of resample ``b``, in
            draw order.
        baseline: (B, S_baseline) int, the baseline seeds (indices) of each resample.
        candidate: (B, S_candidate) int, the candidate seeds of each resample.
    """

    worlds: np.ndarray
    baseline: np.ndarray
    candidate: np.ndarray

    @property
    def samples(self) -> int:
        return len(self.worlds)

    def multiplicity(self) -> np.ndarray:
        """(B, W) float: how many times each world was drawn in each resample."""
        b, w = self.worlds.shape
        flat = (self.worlds + w * np.arange(b)[:, None]).ravel()
        return np.bincount(flat, minlength=b * w).reshape(b, w).astype(float)


def draw(
    n_worlds: int, n_baseline: int, n_candidate: int, samples: int = SAMPLES, seed: int = 0
) -> Draws:
    """The draws of ``samples`` resamples of ``n_worlds`` worlds and the two sides'
    ``n_baseline`` / ``n_candidate`` seeds (deterministic in ``seed``)."""
    for name, n in (
        ("n_worlds", n_worlds),
        ("n_baseline", n_baseline),
        ("n_candidate", n_candidate),
    ):
        if n < 1:
            raise ValueError(f"{name} must be at least 1, got {n}")
    rng = np.random.default_rng(seed)
    worlds = rng.integers(0, n_worlds, size=(samples, n_worlds))
    baseline = rng.integers(0, n_baseline, size=(samples, n_baseline))
    candidate = rng.integers(0, n_candidate, size=(samples, n_candidate))
    return Draws(worlds, baseline, candidate)


def seed_mean(per_seed: np.ndarray, picks: np.ndarray) -> np.ndarray:
    """(B,) mean over each resample's drawn seeds: ``per_seed`` (B, S) holds seed ``s``'s
    metric on resample ``b``'s worlds, ``picks`` (B, S') the drawn seed indices."""
    return np.take_along_axis(per_seed, picks, axis=1).mean(axis=1)


def two_level_interval(
    statistic: Callable[[Draws], dict[str, np.ndarray]],
    n_worlds: int,
    n_baseline: int,
    n_candidate: int,
    samples: int = SAMPLES,
    seed: int = 0,
) -> dict[str, tuple[float, float]]:
    """The interval of every difference ``statistic`` computes on the draws of
    :func:`draw`: ``statistic(draws)`` returns ``{name: (B,) candidate − baseline per
    resample}``; the result is ``{name: (ci_low, ci_high)}``."""
    draws = draw(n_worlds, n_baseline, n_candidate, samples, seed)
    return {name: percentile_interval(boot) for name, boot in statistic(draws).items()}
