"""The closed-loop table: policies on the same test worlds, with their failure anatomy.

Issue 29's table (README "Closed loop"): each *arm* is a label and one or more policies
(the training seeds of one recipe, or a rule: ``expert``, ``greedy-safe``, the knowing
experts ``expert-own``, ``expert-own-memory``), all played
inside the safe sequential execution on the same ``maps`` worlds of one env config
(evaluation stream ``seed``; :func:`mrpp_agents.bench.episodes.policy_episodes`, cached).

Per arm: the mean over its seeds of the success rate, all robots home, flowtime increase
of the robots that arrive, revisit rate and the failure anatomy
(:func:`mrpp_agents.bench.anatomy.failure_anatomy`: wandered / stalled shares of the
failed robots), each seed's values beside; and for every arm but the ``baseline``, arm −
baseline — and any further ``pairs`` (candidate, baseline) — with the two-level
bootstrap over both sides' seeds and the worlds
(:func:`mrpp_agents.bench.paired.closed_loop_difference`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mrpp_agents.bench.anatomy import failure_anatomy
from mrpp_agents.bench.episodes import policy_episodes
from mrpp_agents.bench.paired import closed_loop_difference
from mrpp_env.config import EnvConfig
from mrpp_env.metrics import flowtime_increase

__all__ = ["COLUMNS", "closed_loop_table", "markdown"]

COLUMNS: tuple[tuple[str, str], ...] = (
    ("success_rate", "SR"),
    ("all_home", "all home"),
    ("flowtime_increase_success", "FT (arrived)"),
    ("revisit_rate", "revisits"),
    ("wandered", "failed: wandered"),
    ("stalled", "failed: stalled"),
)
"""The table's measures (keys of an arm's ``mean``) and their column titles."""

DIFFERENCES = ("success_rate", "all_success_rate", "flowtime_increase_common")


def closed_loop_table(
    arms: Mapping[str, Sequence[str | os.PathLike]],
    config: EnvConfig,
    maps: int,
    seed: int,
    cache: str | os.PathLike,
    baseline: str | None = None,
    samples: int = 1000,
    progress: bool = False,
    pairs: Sequence[tuple[str, str]] = (),
) -> dict[str, Any]:
    """Every arm's episodes, anatomy and difference to ``baseline`` (module docstring).

    Args:
        arms: ``{label: [policy, ...]}``; a policy is a run folder or a registry name.
        config, maps, seed: the test worlds.
        cache: folder for the named policies' episodes (runs cache in their folders).
        baseline: the arm every other arm is compared with (``None``: none).
        pairs: further ``(candidate, baseline)`` comparisons of two arms.

    Returns:
        ``{"maps", "seed", "env", "arms": {label: {"policies", "per_seed", "mean"}},
        "baseline", "differences": {"cand − base": {metric: {"value", "ci_low",
        "ci_high"}}}}``.
    """
    compared = [(label, baseline) for label in arms if baseline is not None and label != baseline]
    compared += [tuple(p) for p in pairs if tuple(p) not in compared]
    for name, label in [("baseline", baseline)] + [("pairs", x) for p in pairs for x in p]:
        if label is not None and label not in arms:
            raise ValueError(f"closed_loop_table: {name} names {label!r}, not an arm {list(arms)}")
    episodes = {
        label: [policy_episodes(p, config, maps, seed, cache, progress=progress) for p in ps]
        for label, ps in arms.items()
    }
    out: dict[str, Any] = {"maps": maps, "seed": seed, "env": config.to_dict(), "arms": {}}
    for label, seeds in episodes.items():
        per_seed = [
            {
                **failure_anatomy(e, config.l_step),
                "flowtime_increase_success": flowtime_increase(e, "success"),
            }
            for e in seeds
        ]
        mean = {k: _mean_over_seeds([s[k] for s in per_seed]) for k, _ in COLUMNS}
        out["arms"][label] = {
            "policies": [str(p) for p in arms[label]],
            "per_seed": per_seed,
            "mean": mean,
        }
    out["baseline"] = baseline
    out["differences"] = {}
    for cand, base in compared:
        diff = closed_loop_difference(episodes[base], episodes[cand], samples)
        out["differences"][f"{cand} − {base}"] = {k: diff[k] for k in DIFFERENCES}
    return out


def _mean_over_seeds(values: Sequence[float]) -> float:
    """Mean of the seeds' finite values (a seed without failed robots has NaN shares);
    NaN when none is finite."""
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def _points(d: Mapping[str, float]) -> str:
    return f"{100 * d['value']:+.1f} [{100 * d['ci_low']:+.1f}, {100 * d['ci_high']:+.1f}]"


def markdown(table: Mapping[str, Any]) -> str:
    """The table (means over seeds) and the differences in points with 95 % intervals."""
    head = "| arm | seeds | " + " | ".join(title for _, title in COLUMNS) + " |"
    lines = [head, "|---" * (len(COLUMNS) + 2) + "|"]
    for label, arm in table["arms"].items():
        cells = [f"{arm['mean'][k]:.3f}" for k, _ in COLUMNS]
        lines.append(f"| {label} | {len(arm['per_seed'])} | " + " | ".join(cells) + " |")
    if table["differences"]:
        lines += ["", "| difference | SR | all home | FT (common) |", "|---|---|---|---|"]
        for label, d in table["differences"].items():
            lines.append(f"| {label} | " + " | ".join(_points(d[k]) for k in DIFFERENCES) + " |")
    return "\n".join(lines) + "\n"
