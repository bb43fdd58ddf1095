"""A run's closed-loop episodes on a fixed sample of worlds, cached in its run folder.

Every comparison that pairs policies per world (:func:`mrpp_agents.bench.paired.
closed_loop_difference`) needs each network's episodes on the *same* worlds: the
evaluation stream ``seed`` of :func:`mrpp_agents.evaluation.closed_loop.evaluate` with
the same env config and map count. :func:`run_episodes` evaluates a run's ``best.pt``
once and keeps the records in ``RUN/FILE`` (``.npz``, :func:`~mrpp_agents.bench.paired.
save_episodes`), so a rerun of a comparison reads them instead of replaying the worlds.
The file name must say which sample it holds (a different sample needs another name);
:func:`run_episodes` refuses a cached file with another number of worlds.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from mrpp_agents.bench.paired import load_episodes, save_episodes
from mrpp_env.config import EnvConfig
from mrpp_env.metrics import EpisodeRecord

__all__ = ["KNOWING_EXPERTS", "episodes_cache_file", "policy_episodes", "run_episodes"]


KNOWING_EXPERTS: dict[str, str] = {
    "expert-own": "own",
    "expert-own-memory": "own-memory",
    "expert-1-hop": "1-hop",
    "expert-1-hop-memory": "1-hop-memory",
}
"""Rule names of :func:`policy_episodes` for the expert that plans with only what the
robot knows (``EnvConfig.expert_knowledge``)."""


def episodes_cache_file(config: EnvConfig, maps: int, seed: int) -> str:
    """The cache file name of a run's episodes on ``maps`` worlds of ``config`` (its map
    type and the first 10 hex digits of the SHA-256 of its ``to_dict()``: two configs of
    one map type never share a cache), evaluation stream ``seed``. Shared by the
    comparisons that test on the same sample, so a run's episodes are played once."""
    text = json.dumps(config.to_dict(), sort_keys=True)
    digest = hashlib.sha256(text.encode()).hexdigest()[:10]
    return f"episodes-test-{config.map_type}-{digest}-{maps}-seed{seed}.npz"


def run_episodes(
    run: str | os.PathLike,
    file: str,
    config: EnvConfig,
    maps: int,
    seed: int,
    *,
    safety: bool = True,
    progress: bool = False,
) -> list[EpisodeRecord]:
    """``run``'s ``best.pt`` on ``maps`` worlds of ``config`` (its ``map_type``;
    evaluation stream ``seed``), inside the safe sequential execution when ``safety``;
    cached in ``run/file``.

    Returns:
        One :class:`~mrpp_env.metrics.EpisodeRecord` per world, in stream order.

    Raises:
        ValueError: the cached file holds another number of worlds (naming the file).
    """
    return _cached(Path(run) / file, str(run), config, maps, seed, safety, progress)


def _cached(
    path: Path, policy: str, config: EnvConfig, maps: int, seed: int, safety: bool, progress: bool
) -> list[EpisodeRecord]:
    """The episodes in ``path``, or ``policy`` (what ``resolve_policy`` accepts) played
    and saved there; a cached file of another number of worlds is refused."""
    if path.exists():
        records = load_episodes(path)
        if len(records) != maps:
            raise ValueError(
                f"{path} holds {len(records)} worlds, not maps={maps}: a cache of another "
                "sample (give another file name or delete it)"
            )
        return records
    from mrpp_agents.evaluation.closed_loop import evaluate  # lazy: torch

    result = evaluate(
        policy,
        map_type=config.map_type,
        maps=maps,
        seed=seed,
        safety=safety,
        base_config=config,
        progress=progress,
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    records = list(result.records)
    save_episodes(path, records)
    return records


def policy_episodes(
    policy: str | os.PathLike,
    config: EnvConfig,
    maps: int,
    seed: int,
    cache: str | os.PathLike,
    *,
    progress: bool = False,
) -> list[EpisodeRecord]:
    """The episodes of ``policy`` on ``maps`` worlds of ``config`` (stream ``seed``),
    inside the safe execution: a run folder through :func:`run_episodes` (cached in the
    run folder; a run trained with extra map channels plays on ``config`` with their
    fields (``trail_length``, ``memory_scale``), as every evaluation of it does, and its
    cache is named by that config — the same worlds), or a named policy of :func:`mrpp_agents.policies.registry.resolve_policy`
    (``"expert"``, ``"greedy-safe"``, a shipped pretrained name; cached in
    ``cache/<name>--<file>``; the expert runs without the layer, as every evaluation
    does), or a knowing expert of :data:`KNOWING_EXPERTS` (the expert on ``config`` with
    that ``expert_knowledge``, :mod:`mrpp_env.knowledge`: what the information of the
    robot's own view allows)."""
    if Path(policy).is_dir():
        from mrpp_agents.policies.registry import run_env_overrides
        from mrpp_agents.runs.checkpoint import read_run_config

        config = config.replace(**run_env_overrides(read_run_config(policy)))
        file = episodes_cache_file(config, maps, seed)
        return run_episodes(policy, file, config, maps, seed, progress=progress)
    name = str(policy)
    if name in KNOWING_EXPERTS:
        config, name = config.replace(expert_knowledge=KNOWING_EXPERTS[name]), "expert"
    file = episodes_cache_file(config, maps, seed)
    return _cached(Path(cache) / f"{policy}--{file}", name, config, maps, seed, True, progress)
