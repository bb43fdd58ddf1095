"""Paired comparisons of two policies, and the per-cell artifacts they are computed from.

Artifacts (written into a cell's run directory, read by comparison cells):

* ``predictions-test.npz`` (and ``predictions-test-no-edges.npz``): the
  :class:`~mrpp_env.action_metrics.Predictions` of a policy on a data set's test split —
  every live robot, in split order, so two policies' files line up robot by robot.
* ``episodes.npz``: the per-map :class:`~mrpp_env.metrics.EpisodeRecord` arrays of a
  closed-loop evaluation (``M`` maps × ``N`` robots), map ``m`` being the same world for
  every policy evaluated with the same seed.

:func:`load_episodes` is the one reader of per-map episode records: it also reads an
evaluation report (``EvaluationResult.to_json``, e.g. the ``eval_*.json`` files the
fine-tuning experiment cached before it ran in the harness).

Differences (candidate − baseline), each with a 95 % percentile interval of the
**two-level bootstrap** of :mod:`mrpp_agents.bench.bootstrap`: each side may have several
training seeds (one network each); every resample draws the seeds of each side with
replacement and the test worlds with replacement (shared by both sides), so the interval
covers both the training seed and the test sample. With one seed per side it is the
paired bootstrap over worlds.

* :func:`open_loop_difference` — accuracy, accuracy within 2 cm and regret on the same
  test robots.
* :func:`closed_loop_difference` — success rate, all-robots-home rate, flowtime increase
  (over the robots each policy brought home, and over only the robots **both** brought
  home, so that a policy is not rewarded for failing hard cases), makespan and
  collisions per robot, on the same maps.

:func:`open_loop_resamples` and :func:`closed_loop_resamples` return the per-resample
differences for given :class:`~mrpp_agents.bench.bootstrap.Draws` (the tests check them
against a literal resampling).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from mrpp_agents.bench.bootstrap import SAMPLES, Draws, seed_mean, two_level_interval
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
    "closed_loop_resamples",
    "load_episodes",
    "load_predictions",
    "open_loop_difference",
    "open_loop_resamples",
    "save_episodes",
    "save_predictions",
]

PREDICTIONS_FILE = "predictions-test.npz"
PREDICTIONS_NO_EDGES_FILE = "predictions-test-no-edges.npz"
EPISODES_FILE = "episodes.npz"

_PRED_FIELDS = ("actions", "labels", "costs", "worlds")
_EPISODE_FIELDS = ("reached", "path_length", "expert_length", "collisions", "reach_step")
_OPTIONAL_EPISODE_FIELDS = ("revisits", "robot_steps")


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
    for name in _OPTIONAL_EPISODE_FIELDS:  # stored only when every record holds them
        if records and all(getattr(r, name) is not None for r in records):
            arrays[name] = np.stack([np.asarray(getattr(r, name)) for r in records])
    _save_npz(path, arrays)


def load_episodes(path: str | os.PathLike, max_cycles: int | None = None) -> list[EpisodeRecord]:
    """The per-map records saved at ``path``: an ``episodes.npz`` of
    :func:`save_episodes`, or a ``.json`` evaluation report
    (``EvaluationResult.to_json()``, whose ``per_map`` lists ``reached``,
    ``path_length``, ``expert_length``, ``collisions``, ``reach_step`` and ``steps``).
    A report holds no lifetime unless it has a ``max_cycles`` key; ``max_cycles`` gives
    it otherwise (``ValueError`` naming the file when neither does). A report's records
    have no ``policy_seconds`` / ``decisions`` (0). The revisit counts
    (``revisits``, ``robot_steps``) are read when the file has them (``None``
    otherwise: files written before they were recorded)."""
    if Path(path).suffix == ".json":
        return _episodes_from_report(Path(path), max_cycles)
    with np.load(path, allow_pickle=False) as d:
        optional = [name for name in _OPTIONAL_EPISODE_FIELDS if name in d.files]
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
                **{name: d[name][m] for name in optional},
            )
            for m in range(len(d["steps"]))
        ]


def _episodes_from_report(path: Path, max_cycles: int | None) -> list[EpisodeRecord]:
    report = json.loads(path.read_text(encoding="utf-8"))
    lifetime = report.get("max_cycles", max_cycles)
    if lifetime is None:
        raise ValueError(f"{path}: the report has no max_cycles; give max_cycles=")
    return [
        EpisodeRecord(
            reached=np.asarray(m["reached"], dtype=bool),
            path_length=np.asarray(m["path_length"], dtype=np.float64),
            expert_length=np.asarray(m["expert_length"], dtype=np.float64),
            collisions=np.asarray(m["collisions"], dtype=np.int64),
            reach_step=np.asarray(m["reach_step"], dtype=np.int64),
            steps=int(m["steps"]),
            max_cycles=int(lifetime),
        )
        for m in report["per_map"]
    ]


def _save_npz(path: str | os.PathLike, arrays: dict[str, np.ndarray]) -> None:
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)


# --------------------------------------------------------------------------- open loop


def _per_world(predictions: Predictions, worlds: np.ndarray) -> dict[str, np.ndarray]:
    """Per-world sums of each open-loop metric, worlds in the order of ``worlds``."""
    index = np.searchsorted(worlds, predictions.worlds)
    return {
        name: np.bincount(index, weights=values, minlength=len(worlds))
        for name, values in predictions.per_robot().items()
    }


def _open_loop_sums(
    baseline: Sequence[Predictions], candidate: Sequence[Predictions]
) -> tuple[np.ndarray, list[dict[str, np.ndarray]], list[dict[str, np.ndarray]]]:
    """(robots per world (W,), per-world sums of each baseline / candidate seed)."""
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
    return (
        counts,
        [_per_world(p, worlds) for p in baseline],
        [_per_world(p, worlds) for p in candidate],
    )


def _open_loop_boot(counts, base, cand, draws: Draws) -> dict[str, np.ndarray]:
    # every seed scores the same robots, so the drawn worlds' robot count is shared and
    # the mean over drawn seeds of (sum / count) is (mean of the sums) / count
    mult = draws.multiplicity()
    total = mult @ counts
    out = {}
    for name in OPEN_LOOP_METRICS:
        b = np.stack([x[name] for x in base])  # (Sb, W)
        c = np.stack([x[name] for x in cand])
        b_boot = np.einsum("sw,sw->s", mult, b[draws.baseline].mean(1)) / total
        c_boot = np.einsum("sw,sw->s", mult, c[draws.candidate].mean(1)) / total
        out[name] = c_boot - b_boot
    return out


def open_loop_resamples(
    baseline: Sequence[Predictions], candidate: Sequence[Predictions], draws: Draws
) -> dict[str, np.ndarray]:
    """``{metric: (B,) candidate − baseline}`` on each resample of ``draws`` (worlds in
    sorted world-id order; see :mod:`mrpp_agents.bench.bootstrap`)."""
    return _open_loop_boot(*_open_loop_sums(baseline, candidate), draws)


def open_loop_difference(
    baseline: Sequence[Predictions],
    candidate: Sequence[Predictions],
    samples: int = SAMPLES,
    seed: int = 0,
) -> dict[str, dict[str, float]]:
    """``mean over candidate seeds − mean over baseline seeds`` of each open-loop metric
    (pooled over the test robots), with the two-level bootstrap of
    :mod:`mrpp_agents.bench.bootstrap` (the resampled unit: test worlds).

    Args:
        baseline, candidate: one :class:`Predictions` per training seed, all on the same
            robots (same labels and worlds).

    Returns:
        ``{metric: {"value", "ci_low", "ci_high"}}``.
    """
    counts, base, cand = _open_loop_sums(baseline, candidate)
    ci = two_level_interval(
        lambda draws: _open_loop_boot(counts, base, cand, draws),
        len(counts),
        len(base),
        len(cand),
        samples,
        seed,
    )
    out = {}
    for name in OPEN_LOOP_METRICS:
        b = np.stack([x[name] for x in base])
        c = np.stack([x[name] for x in cand])
        value = c.mean(0).sum() / counts.sum() - b.mean(0).sum() / counts.sum()
        out[name] = {"value": float(value), "ci_low": ci[name][0], "ci_high": ci[name][1]}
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

COMMON = "flowtime_increase_common"

Seeds = Sequence[Sequence[EpisodeRecord]]
"""One side of a closed-loop comparison: one per-map record list per training seed."""


def _as_seeds(side: Sequence[EpisodeRecord] | Seeds) -> list[list[EpisodeRecord]]:
    """``side`` as a list of seeds; a flat list of records is one seed (the old form)."""
    side = list(side)
    if side and isinstance(side[0], EpisodeRecord):
        return [side]
    return [list(s) for s in side]


def _check_same_worlds(baseline: list[list[EpisodeRecord]], candidate: list[list[EpisodeRecord]]):
    """Every seed of both sides must hold the same maps as baseline seed 0: the same
    number, and on each map the same team size and expert start→goal lengths (the
    records carry no world id; the expert's geodesics identify a world's layout)."""
    if not baseline or not candidate:
        raise ValueError("closed_loop_difference needs at least one seed per side")
    reference = baseline[0]
    for side, seeds in (("baseline", baseline), ("candidate", candidate)):
        for s, records in enumerate(seeds):
            if len(records) != len(reference) or not records:
                raise ValueError(
                    "paired episodes must be non-empty and of equal length: baseline seed 0 "
                    f"has {len(reference)} maps, {side} seed {s} has {len(records)}"
                )
            for m, (r, ref) in enumerate(zip(records, reference)):
                if r.n_robots != ref.n_robots or not np.array_equal(
                    r.expert_length, ref.expert_length
                ):
                    raise ValueError(
                        f"{side} seed {s} map {m} is not the world of baseline seed 0 map "
                        f"{m} (team size {r.n_robots} vs {ref.n_robots}, or other expert "
                        "start→goal lengths): paired episodes must be on the same worlds"
                    )


class _Side:
    """One side's seeds as arrays: per-map integer tallies (S, M) and per-robot
    ``reached`` / flowtime ``increase`` (S, R), the robots of the maps in map order."""

    def __init__(self, seeds: list[list[EpisodeRecord]]):
        self.reached = np.stack([np.concatenate([r.reached for r in s]) for s in seeds])
        self.increase = np.stack([np.concatenate([r.increase for r in s]) for s in seeds])
        self.tally = {
            "reached": [[r.reached.sum() for r in s] for s in seeds],
            "all_home": [[r.reached.all() for r in s] for s in seeds],
            "collisions": [[r.collisions.sum() for r in s] for s in seeds],
            "makespan": [[r.makespan for r in s] for s in seeds],
        }
        self.tally = {k: np.array(v, dtype=float) for k, v in self.tally.items()}

    def per_seed(self, mult: np.ndarray, robots: np.ndarray) -> dict[str, np.ndarray]:
        """(B, S) value of each tally metric per resample and seed: exact integer sums
        over the drawn worlds, then one division (as the plain metric functions do)."""
        maps = mult.sum(1, keepdims=True)
        robots = robots[:, None]
        return {
            "success_rate": (mult @ self.tally["reached"].T) / robots,
            "all_success_rate": (mult @ self.tally["all_home"].T) / maps,
            "makespan": (mult @ self.tally["makespan"].T) / maps,
            "collisions_per_robot": (mult @ self.tally["collisions"].T) / robots,
        }


def _mean_or_nan(x: np.ndarray) -> float:
    return float(x.mean()) if len(x) else float("nan")


def _closed_loop_boot(base: _Side, cand: _Side, sizes: np.ndarray, draws: Draws):
    mult = draws.multiplicity()
    robots = mult @ sizes.astype(float)
    b_tally, c_tally = base.per_seed(mult, robots), cand.per_seed(mult, robots)
    starts = np.cumsum(sizes) - sizes
    sb, sc = len(base.reached), len(cand.reached)
    ft_b, ft_c = np.empty((draws.samples, sb)), np.empty((draws.samples, sc))
    common = np.empty((draws.samples, sb, sc))
    for k, row in enumerate(draws.worlds):
        # the robots of the drawn worlds, in draw order (as concatenating the records):
        # flowtime means are taken over the same floats in the same order as the plain
        # metric, so one seed per side reproduces the paired map bootstrap bit for bit
        lens = sizes[row]
        idx = np.arange(lens.sum()) + np.repeat(starts[row] - (np.cumsum(lens) - lens), lens)
        b_hit, b_inc = base.reached[:, idx], base.increase[:, idx]
        c_hit, c_inc = cand.reached[:, idx], cand.increase[:, idx]
        ft_b[k] = [_mean_or_nan(b_inc[i][b_hit[i]]) for i in range(sb)]
        ft_c[k] = [_mean_or_nan(c_inc[j][c_hit[j]]) for j in range(sc)]
        for i in range(sb):
            for j in range(sc):
                both = b_hit[i] & c_hit[j]
                common[k, i, j] = (
                    _mean_or_nan(c_inc[j][both]) - _mean_or_nan(b_inc[i][both])
                    if both.any()
                    else float("nan")
                )
    b_tally["flowtime_increase_success"] = ft_b
    c_tally["flowtime_increase_success"] = ft_c
    out = {
        name: seed_mean(c_tally[name], draws.candidate) - seed_mean(b_tally[name], draws.baseline)
        for name in CLOSED_LOOP_METRICS
    }
    rows = np.arange(draws.samples)[:, None, None]
    out[COMMON] = common[rows, draws.baseline[:, :, None], draws.candidate[:, None, :]].mean(
        axis=(1, 2)
    )
    return out


def _closed_loop_inputs(baseline, candidate):
    baseline, candidate = _as_seeds(baseline), _as_seeds(candidate)
    _check_same_worlds(baseline, candidate)
    sizes = np.array([r.n_robots for r in baseline[0]], dtype=np.int64)
    return baseline, candidate, _Side(baseline), _Side(candidate), sizes


def closed_loop_resamples(
    baseline: Sequence[EpisodeRecord] | Seeds,
    candidate: Sequence[EpisodeRecord] | Seeds,
    draws: Draws,
) -> dict[str, np.ndarray]:
    """``{metric: (B,) candidate − baseline}`` on each resample of ``draws``, for the
    metrics of :func:`closed_loop_difference` (what its interval is the percentile
    interval of)."""
    _, _, base, cand, sizes = _closed_loop_inputs(baseline, candidate)
    return _closed_loop_boot(base, cand, sizes, draws)


def closed_loop_difference(
    baseline: Sequence[EpisodeRecord] | Seeds,
    candidate: Sequence[EpisodeRecord] | Seeds,
    samples: int = SAMPLES,
    seed: int = 0,
) -> dict[str, dict[str, float]]:
    """``mean over candidate seeds − mean over baseline seeds`` of each of
    :data:`CLOSED_LOOP_METRICS`, and ``flowtime_increase_common``, with the two-level
    bootstrap of :mod:`mrpp_agents.bench.bootstrap` (the resampled unit: maps).

    Args:
        baseline, candidate: one list of per-map records per training seed, every list on
            the same maps in the same order (``side[s][m]`` is map ``m``); a flat list of
            records is one seed (one network). Checked: equal map counts, and per map the
            same team size and expert start→goal lengths (the records carry no world id).
        samples, seed: number of resamples and the generator's seed.

    A resample's value of a metric, per seed, is the plain metric function on the drawn
    maps' records (a map drawn twice counts twice): success rate = robots home / robots
    of the drawn maps; flowtime increase = mean over the robots of the drawn maps that
    this seed brought home; all-home rate and makespan = means over the drawn maps;
    collisions = collided steps / robots. Each side's value is the mean over its drawn
    seeds. ``flowtime_increase_common`` is the mean over every pair (drawn baseline seed
    ``i``, drawn candidate seed ``j``) of ``FT(j) − FT(i)``, both over the robots that
    ``i`` and ``j`` both brought home. With one seed per side the result equals, metric
    by metric, :func:`mrpp_env.metrics.paired_bootstrap_ci` with the same ``seed``.

    Returns:
        ``{metric: {"value", "ci_low", "ci_high"}}`` (value on all maps and seeds).
    """
    baseline, candidate, base, cand, sizes = _closed_loop_inputs(baseline, candidate)
    ci = two_level_interval(
        lambda draws: _closed_loop_boot(base, cand, sizes, draws),
        len(sizes),
        len(baseline),
        len(candidate),
        samples,
        seed,
    )
    out = {}
    for name, fn in CLOSED_LOOP_METRICS.items():
        value = np.mean([fn(c) for c in candidate]) - np.mean([fn(b) for b in baseline])
        out[name] = {"value": float(value), "ci_low": ci[name][0], "ci_high": ci[name][1]}
    value = np.mean(
        [_common_flowtime(c, b) - _common_flowtime(b, c) for b in baseline for c in candidate]
    )
    out[COMMON] = {"value": float(value), "ci_low": ci[COMMON][0], "ci_high": ci[COMMON][1]}
    return out
