"""The two-level bootstrap (training seeds × test worlds) of the paired comparisons.

Each vectorised resampling is checked against a brute-force reference that uses the
SAME draws (:func:`mrpp_agents.bench.bootstrap.draw`): an explicit loop over resamples
that builds each resampled data set literally (the drawn worlds' records / robots, once
per drawn seed) and calls the plain metric functions. Then statistical sanity: one seed
per side is the paired bootstrap over maps, seed variance widens the interval, and the
interval covers a known difference about 95 % of the time where the map-only one does not.
"""

from __future__ import annotations

import numpy as np
import pytest

from mrpp_agents.bench.bootstrap import draw, percentile_interval, two_level_interval
from mrpp_agents.bench.paired import (
    CLOSED_LOOP_METRICS,
    closed_loop_difference,
    closed_loop_resamples,
    open_loop_difference,
    open_loop_resamples,
)
from mrpp_env.action_metrics import METRICS as OPEN_LOOP_METRICS
from mrpp_env.action_metrics import Predictions
from mrpp_env.metrics import EpisodeRecord, paired_bootstrap_ci

PLAIN = CLOSED_LOOP_METRICS  # the plain metric functions, applied to literal resamples
COMMON = "flowtime_increase_common"


# ----------------------------------------------------------------- synthetic episodes


def _worlds(rng, maps: int) -> list[np.ndarray]:
    """Expert start→goal lengths of ``maps`` worlds with 2..5 robots each."""
    return [rng.uniform(1.0, 4.0, rng.integers(2, 6)) for _ in range(maps)]


def _episodes(rng, worlds, p_home: float, max_cycles: int = 20) -> list[EpisodeRecord]:
    """One policy's records on ``worlds``: each robot home with probability ``p_home``."""
    out = []
    for expert in worlds:
        n = len(expert)
        reached = rng.random(n) < p_home
        out.append(
            EpisodeRecord(
                reached=reached,
                path_length=expert * (1.0 + rng.uniform(0.0, 0.6, n)),
                expert_length=expert.copy(),
                collisions=rng.integers(0, 3, n),
                reach_step=np.where(reached, rng.integers(1, max_cycles, n), -1),
                steps=max_cycles,
                max_cycles=max_cycles,
            )
        )
    return out


def _plain_common(b: list[EpisodeRecord], c: list[EpisodeRecord]) -> float:
    """FT(c) − FT(b) over the robots both brought home, from concatenated records."""
    both = np.concatenate([x.reached for x in b]) & np.concatenate([y.reached for y in c])
    if not both.any():
        return float("nan")
    inc_b = np.concatenate([(x.path_length - x.expert_length) / x.expert_length for x in b])
    inc_c = np.concatenate([(y.path_length - y.expert_length) / y.expert_length for y in c])
    return float(inc_c[both].mean() - inc_b[both].mean())


def _brute_closed(baseline, candidate, draws) -> dict[str, np.ndarray]:
    """The resample values, literally: per resample, each drawn seed's records of the
    drawn maps, the plain metric per seed, the mean over drawn seeds, the difference."""
    out = {name: [] for name in [*PLAIN, COMMON]}
    for k in range(draws.samples):
        maps = draws.worlds[k]
        base = [[baseline[s][m] for m in maps] for s in draws.baseline[k]]
        cand = [[candidate[s][m] for m in maps] for s in draws.candidate[k]]
        for name, fn in PLAIN.items():
            out[name].append(np.mean([fn(c) for c in cand]) - np.mean([fn(b) for b in base]))
        out[COMMON].append(np.mean([_plain_common(b, c) for b in base for c in cand]))
    return {name: np.array(v) for name, v in out.items()}


@pytest.mark.parametrize("n_base,n_cand", [(1, 1), (2, 3), (1, 3)])
def test_closed_loop_resamples_match_the_literal_resampling(n_base, n_cand) -> None:
    rng = np.random.default_rng(n_base * 10 + n_cand)
    worlds = _worlds(rng, 6)
    # a weak baseline (some resamples have no robot home: FT undefined, dropped)
    baseline = [_episodes(rng, worlds, 0.15 + 0.1 * s) for s in range(n_base)]
    candidate = [_episodes(rng, worlds, 0.5 + 0.1 * s) for s in range(n_cand)]
    draws = draw(6, n_base, n_cand, samples=80, seed=3)
    fast = closed_loop_resamples(baseline, candidate, draws)
    slow = _brute_closed(baseline, candidate, draws)
    assert fast.keys() == slow.keys()
    for name in slow:
        np.testing.assert_allclose(fast[name], slow[name], rtol=0, atol=1e-12, err_msg=name)
    assert np.isnan(slow[COMMON]).any() or np.isnan(slow["flowtime_increase_success"]).any()
    # the interval is the percentile interval of those values, the value is on all data
    got = closed_loop_difference(baseline, candidate, samples=80, seed=3)
    for name in slow:
        lo, hi = percentile_interval(slow[name])
        assert got[name]["ci_low"] == pytest.approx(lo, abs=1e-12)
        assert got[name]["ci_high"] == pytest.approx(hi, abs=1e-12)
    for name, fn in PLAIN.items():
        want = np.mean([fn(c) for c in candidate]) - np.mean([fn(b) for b in baseline])
        assert got[name]["value"] == pytest.approx(want, abs=1e-12)
    want = np.mean([_plain_common(b, c) for b in baseline for c in candidate])
    assert got[COMMON]["value"] == pytest.approx(want, abs=1e-12)


# ----------------------------------------------------------------- synthetic predictions


def _predictions(rng, worlds: np.ndarray, seeds: int, p_hit) -> list[Predictions]:
    """``seeds`` policies on the same robots (label 0; action 0 hits, 1..8 misses)."""
    r = len(worlds)
    labels = np.zeros(r, dtype=int)
    costs = rng.uniform(0.0, 0.1, (r, 9))
    out = []
    for _ in range(seeds):
        hit = rng.random(r) < np.broadcast_to(p_hit, (r,))
        actions = np.where(hit, 0, rng.integers(1, 9, r))
        out.append(Predictions(actions, labels, costs, worlds))
    return out


def _score(p: Predictions, robots: np.ndarray, name: str) -> float:
    """The plain open-loop metric of ``p`` on the robots ``robots`` (repeats count)."""
    sub = Predictions(p.actions[robots], p.labels[robots], p.costs[robots], p.worlds[robots])
    return float(sub.per_robot()[name].mean())


def _brute_open(baseline, candidate, draws) -> dict[str, np.ndarray]:
    ids = np.unique(baseline[0].worlds)  # draws index the worlds in sorted id order
    out = {name: [] for name in OPEN_LOOP_METRICS}
    for k in range(draws.samples):
        robots = np.concatenate(
            [np.flatnonzero(baseline[0].worlds == ids[w]) for w in draws.worlds[k]]
        )
        for name in OPEN_LOOP_METRICS:
            c = np.mean([_score(candidate[s], robots, name) for s in draws.candidate[k]])
            b = np.mean([_score(baseline[s], robots, name) for s in draws.baseline[k]])
            out[name].append(c - b)
    return {name: np.array(v) for name, v in out.items()}


def test_open_loop_resamples_match_the_literal_resampling() -> None:
    rng = np.random.default_rng(4)
    worlds = np.sort(rng.choice([3, 8, 11, 20, 42], 60))  # sparse ids, 5 worlds
    baseline = _predictions(rng, worlds, 2, 0.4)
    candidate = _predictions(rng, worlds, 3, 0.6)
    draws = draw(5, 2, 3, samples=60, seed=9)
    fast = open_loop_resamples(baseline, candidate, draws)
    slow = _brute_open(baseline, candidate, draws)
    got = open_loop_difference(baseline, candidate, samples=60, seed=9)
    for name in OPEN_LOOP_METRICS:
        np.testing.assert_allclose(fast[name], slow[name], rtol=0, atol=1e-12, err_msg=name)
        lo, hi = percentile_interval(slow[name])
        assert (got[name]["ci_low"], got[name]["ci_high"]) == pytest.approx((lo, hi), abs=1e-12)


# ----------------------------------------------------------------- statistical sanity


def test_one_seed_per_side_is_the_paired_map_bootstrap() -> None:
    rng = np.random.default_rng(5)
    worlds = _worlds(rng, 30)
    b, c = _episodes(rng, worlds, 0.6), _episodes(rng, worlds, 0.75)
    nested = closed_loop_difference([b], [c], samples=200, seed=7)
    flat = closed_loop_difference(b, c, samples=200, seed=7)  # the one-network call form
    assert nested == flat
    for name, fn in PLAIN.items():
        value, lo, hi = paired_bootstrap_ci(b, c, fn, samples=200, seed=7)
        assert (nested[name]["value"], nested[name]["ci_low"], nested[name]["ci_high"]) == (
            value,
            lo,
            hi,
        ), name  # bit for bit
    # and FT over the robots both brought home, as the map bootstrap of the plain formula
    picks = np.random.default_rng(7).integers(0, 30, size=(200, 30))
    boot = np.array([_plain_common([b[i] for i in row], [c[i] for i in row]) for row in picks])
    lo, hi = percentile_interval(boot)
    assert (nested[COMMON]["ci_low"], nested[COMMON]["ci_high"]) == pytest.approx(
        (lo, hi), abs=1e-12
    )


def test_seed_variance_widens_the_interval() -> None:
    rng = np.random.default_rng(6)
    worlds = _worlds(rng, 40)
    base = _episodes(rng, worlds, 0.6)
    one = _episodes(rng, worlds, 0.7)
    # three identical runs: no seed variance, the single run's interval (to rounding)
    same = closed_loop_difference([base], [one, one, one], samples=300)
    single = closed_loop_difference([base], [one], samples=300)
    for name in single:
        assert same[name] == pytest.approx(single[name], abs=1e-12), name
    # three runs with the same mean home rate but spread between seeds
    spread = [_episodes(rng, worlds, p) for p in (0.55, 0.7, 0.85)]
    wide = closed_loop_difference([base], spread, samples=300)["success_rate"]
    narrow = same["success_rate"]
    assert wide["ci_high"] - wide["ci_low"] > 1.5 * (narrow["ci_high"] - narrow["ci_low"])


def _coverage_case(rng, seeds: int, worlds: int, robots: int, tau: float, delta: float):
    """Open-loop accuracy of two recipes on ``worlds`` worlds of ``robots`` robots: a
    world's hit rate ``p_w`` ~ U(0.3, 0.7) is shared; each training seed adds its own
    shift ~ N(0, tau) (candidate: N(delta, tau)), so the recipes differ by ``delta``."""
    ids = np.repeat(np.arange(worlds), robots)
    p = rng.uniform(0.3, 0.7, worlds)[ids]
    base = [_predictions(rng, ids, 1, p + u)[0] for u in rng.normal(0.0, tau, seeds)]
    cand = [_predictions(rng, ids, 1, p + u)[0] for u in rng.normal(delta, tau, seeds)]
    return base, cand


def test_two_level_interval_covers_a_known_difference() -> None:
    """200 repeats (fresh worlds and seeds) of 5 seeds per side, 40 worlds: the two-level
    interval covers the true difference 0.05 in about 95 % of them (measured 96.5 %; the
    band allows for the 1.5 % binomial error and the bootstrap's known bias: slightly
    conservative when world × seed noise dominates, short with few seeds). Resampling
    worlds only (the seed-mean per world, as the RL gains did) covers it far less often."""
    rng = np.random.default_rng(1)
    delta, repeats, covered, covered_maps = 0.05, 200, 0, 0
    for r in range(repeats):
        base, cand = _coverage_case(rng, 5, 40, 15, 0.03, delta)
        got = open_loop_difference(base, cand, samples=300, seed=r)["accuracy"]
        covered += got["ci_low"] <= delta <= got["ci_high"]
        b = np.mean([p.per_robot()["accuracy"] for p in base], 0)
        c = np.mean([p.per_robot()["accuracy"] for p in cand], 0)
        per_world = np.bincount(base[0].worlds, weights=c - b)
        robots = np.bincount(base[0].worlds).astype(float)

        def map_only(draws, per_world=per_world, robots=robots):
            mult = draws.multiplicity()
            return {"accuracy": (mult @ per_world) / (mult @ robots)}

        lo, hi = two_level_interval(map_only, 40, 1, 1, samples=300, seed=r)["accuracy"]
        covered_maps += lo <= delta <= hi
    assert 0.90 <= covered / repeats <= 0.99
    assert covered_maps / repeats < 0.85


# ----------------------------------------------------------------- input checks


def test_closed_loop_rejects_unpaired_worlds() -> None:
    rng = np.random.default_rng(8)
    worlds = _worlds(rng, 5)
    base = [_episodes(rng, worlds, 0.5)]
    other = _episodes(rng, _worlds(rng, 5), 0.5)
    with pytest.raises(ValueError, match="candidate seed 1 map 0 is not the world"):
        closed_loop_difference(base, [_episodes(rng, worlds, 0.5), other])
    with pytest.raises(ValueError, match="candidate seed 0 has 4"):
        closed_loop_difference(base, [base[0][:4]])
    with pytest.raises(ValueError, match="at least one seed per side"):
        closed_loop_difference(base, [])


def test_draw_rejects_empty_sides() -> None:
    with pytest.raises(ValueError, match="n_candidate must be at least 1, got 0"):
        draw(3, 1, 0)
