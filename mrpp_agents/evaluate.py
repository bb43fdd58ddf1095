"""Closed-loop evaluation: run a policy on seeded worlds and report the paper's metrics.

Worlds
    Map ``m`` of an evaluation with seed ``s`` is ``generate_world(config,
    np.random.default_rng([s, EVAL_STREAM, m]))``. Data set worlds are drawn from
    ``default_rng([seed, dataset_id, w])`` with ``dataset_id`` in 0..3, so the two key
    sets never meet: no evaluation world is a training world, whatever the seeds. Every
    policy evaluated with the same seed and map type sees exactly the same worlds
    (paired comparisons).
Policies
    ``"expert"``, a run directory of :func:`mrpp_agents.train.train`, or a shipped
    pretrained name (:data:`mrpp_agents.pretrained.PRETRAINED`). With
    ``safety=True`` (the default, as in the paper's experiments) the policy runs inside
    :class:`~mrpp_agents.safety.SafeSequentialPolicy`; the expert is never wrapped (its
    moves are collision-free by construction).
Metrics
    :mod:`mrpp_env.metrics`, pooled over maps, each with a 95 % bootstrap interval over
    maps (1000 resamples, seeded).
Parallelism
    ``workers`` spawned processes (one torch thread each) each build the policy once
    per block of up to 25 consecutive maps; results are gathered in map order, so they
    do not depend on ``workers``.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import mrpp_env
from mrpp_agents.policy import ExpertPolicy, Policy
from mrpp_agents.pretrained import PRETRAINED
from mrpp_agents.registry import load_policy
from mrpp_agents.safety import SafeSequentialPolicy
from mrpp_env.metrics import EpisodeRecord, summarize

EVAL_STREAM = 100
"""Second entropy word of every evaluation world's generator (data sets use 0..3)."""


def evaluation_layouts(
    config: mrpp_env.EnvConfig, maps: int, seed: int = 0, first: int = 0
) -> list[mrpp_env.WorldLayout]:
    """Worlds ``first .. first+maps-1`` of the evaluation with ``seed``."""
    return [
        mrpp_env.generate_world(config, np.random.default_rng([seed, EVAL_STREAM, m]))
        for m in range(first, first + maps)
    ]


def build_policy(
    spec: str | os.PathLike, config: mrpp_env.EnvConfig, safety: bool = True, device: str = "cpu"
) -> Policy:
    """The policy named by ``spec`` ("expert" or a run directory), optionally wrapped."""
    if str(spec) == "expert":
        return ExpertPolicy()
    if str(spec) not in PRETRAINED and not Path(spec).is_dir():
        raise ValueError(
            f"--policy must be 'expert', a run directory or one of {sorted(PRETRAINED)}, "
            f"got {str(spec)!r}"
        )
    policy = load_policy(spec, device=device)
    return SafeSequentialPolicy(policy, config) if safety else policy


@dataclass(frozen=True)
class _Block:
    spec: str
    config: mrpp_env.EnvConfig
    seed: int
    first: int
    count: int
    safety: bool
    device: str


def _init_worker() -> None:
    import torch

    torch.set_num_threads(1)  # one core per worker process


def run_on_layouts(
    policy: Policy, config: mrpp_env.EnvConfig, layouts: list[mrpp_env.WorldLayout]
) -> list[EpisodeRecord]:
    """One episode of ``policy`` (reset before each) per world, in order, in this process."""
    env = mrpp_env.parallel_env(config)
    records = []
    for layout in layouts:
        policy.reset()
        records.append(mrpp_env.run_episode(env, policy, options={"layout": layout}).record)
    return records


def _run_block(block: _Block) -> list[EpisodeRecord]:
    policy = build_policy(block.spec, block.config, block.safety, block.device)
    layouts = evaluation_layouts(block.config, block.count, block.seed, block.first)
    return run_on_layouts(policy, block.config, layouts)


@dataclass(frozen=True)
class EvaluationResult:
    """Pooled metrics (``summary``: name → value, ci_low, ci_high) and per-map records."""

    policy: str
    map_type: str
    maps: int
    seed: int
    safety: bool
    summary: dict[str, dict[str, float]]
    records: list[EpisodeRecord]

    def to_json(self) -> dict[str, Any]:
        return {
            "policy": self.policy,
            "map_type": self.map_type,
            "maps": self.maps,
            "seed": self.seed,
            "safety": self.safety,
            "summary": self.summary,
            "per_map": [
                {
                    "reached": r.reached.tolist(),
                    "path_length": r.path_length.tolist(),
                    "expert_length": r.expert_length.tolist(),
                    "collisions": r.collisions.tolist(),
                    "reach_step": r.reach_step.tolist(),
                    "steps": r.steps,
                }
                for r in self.records
            ],
        }

    def table(self) -> str:
        lines = [f"{'metric':<28} {'value':>10}   95% CI over {self.maps} maps"]
        for name, m in self.summary.items():
            lines.append(
                f"{name:<28} {m['value']:>10.4f}   [{m['ci_low']:.4f}, {m['ci_high']:.4f}]"
            )
        return "\n".join(lines)


def evaluate(
    policy: str | os.PathLike,
    map_type: str = "complex",
    maps: int = 500,
    seed: int = 0,
    safety: bool = True,
    workers: int = 1,
    gif: int = 0,
    out: str | os.PathLike | None = None,
    base_config: mrpp_env.EnvConfig | None = None,
    device: str = "cpu",
    progress: bool = True,
) -> EvaluationResult:
    """Evaluate ``policy`` on ``maps`` seeded worlds of ``map_type`` (15 robots by default).

    Writes ``evaluation.json`` (and ``episode_{k}.gif`` for the first ``gif`` maps) into
    ``out`` when given.
    """
    from tqdm.auto import tqdm

    if not isinstance(maps, int) or maps < 1:
        raise ValueError(f"maps must be an integer >= 1, got {maps!r}")
    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    spec = str(policy)
    config = (base_config or mrpp_env.EnvConfig()).replace(
        map_type=map_type, expert_labels=spec == "expert"
    )
    build_policy(spec, config, safety, device)  # fail fast on a bad spec
    size = max(1, min(25, -(-maps // workers)))
    blocks = [
        _Block(spec, config, seed, first, min(size, maps - first), safety, device)
        for first in range(0, maps, size)
    ]
    records: list[EpisodeRecord] = []
    bar = tqdm(total=maps, desc=f"evaluate {Path(spec).name}", unit="map", disable=not progress)
    pool = None
    if workers > 1 and len(blocks) > 1:
        # spawn, not fork: a forked child of a process that has used torch's thread pool
        # can deadlock in its first torch op
        pool = mp.get_context("spawn").Pool(workers, initializer=_init_worker)
        results = pool.imap(_run_block, blocks)
    else:
        results = map(_run_block, blocks)
    try:
        for block_records in results:
            records += block_records
            bar.update(len(block_records))
    finally:
        if pool is not None:
            pool.terminate()
        bar.close()
    result = EvaluationResult(
        policy=spec,
        map_type=map_type,
        maps=maps,
        seed=seed,
        safety=safety,
        summary=summarize(records, seed=seed),
        records=records,
    )
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "evaluation.json").write_text(json.dumps(result.to_json(), indent=1) + "\n")
        if gif:
            _write_gifs(spec, config, seed, safety, device, min(gif, maps), out)
    return result


def _write_gifs(spec, config, seed, safety, device, count, out: Path) -> None:
    policy = build_policy(spec, config, safety, device)
    env = mrpp_env.parallel_env(config, render_mode="rgb_array")
    for k, layout in enumerate(evaluation_layouts(config, count, seed)):
        policy.reset()
        mrpp_env.save_episode_gif(env, out / f"episode_{k}.gif", policy, options={"layout": layout})
