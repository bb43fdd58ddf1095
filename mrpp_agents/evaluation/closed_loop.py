"""Closed-loop evaluation: run a policy on seeded worlds and report the paper's metrics.

Worlds
    Map ``m`` of an evaluation with seed ``s`` is ``generate_world(config,
    np.random.default_rng([s, EVAL_STREAM, m]))``. Data set worlds are drawn from
    ``default_rng([seed, dataset_id, w])`` with ``dataset_id`` in 0..3, so the two key
    sets never meet: no evaluation world is a training world, whatever the seeds. Every
    policy evaluated with the same seed and map type sees exactly the same worlds
    (paired comparisons).
Policies
    Anything :func:`mrpp_agents.policies.registry.resolve_policy` accepts: ``"expert"``, a shipped
    pretrained name, a run directory, ``file.py:ATTR`` / ``module:ATTR``, a
    :class:`~mrpp_agents.policies.protocol.Policy` object (``scores(observations, graph, infos) ->
    {agent: (9,) scores}``) or a team function ``fn(observations, infos) -> {agent:
    action}``. Each map starts with ``policy.reset()``. A ``file.py:ATTR`` spec imports
    and runs that file (in every worker too): evaluate only files you trust. Every
    return of the policy is checked against the live agents
    (:mod:`mrpp_agents.policies.output`); a bad one stops the evaluation with an error
    naming the spec, the method, the agent and the value.
Safety layer
    With ``safety=True`` (the default, as in the paper's experiments) the policy runs
    inside :class:`~mrpp_agents.policies.safety.SafeSequentialPolicy`, except

    * the expert (:class:`~mrpp_agents.policies.protocol.ExpertPolicy`), which is never wrapped: it
      is the reference row, as in the paper. It plans on the static map without its
      teammates, so it does collide with them; ``EvaluationResult.safety`` is then
      False and ``notes`` says so (also printed by :meth:`EvaluationResult.table`);
    * a policy that already is a ``SafeSequentialPolicy`` (not wrapped twice).

    Each map's record then carries the layer's episode report (``execution``: how often
    it held a robot whose move was safe in hindsight, how often it turned a move into
    stop, and the robots that waited on each other until the end — deadlocks; see
    :mod:`mrpp_agents.policies.safety`); :attr:`EvaluationResult.execution` sums them
    over maps, and the JSON has both (``execution``, ``per_map[m]["execution"]``).
Expert labels
    The env computes the expert's labels into ``infos`` only for policies that read
    them (``Policy.uses_expert_labels``; ``expert_labels=True`` forces them on, for a
    team function that reads ``infos[a]["expert_action"]``): they cost about a third of
    an env step.
Metrics
    :mod:`mrpp_env.metrics`, pooled over maps, each with a 95 % bootstrap interval over
    maps (1000 resamples, seeded).
Threads (why one by default)
    A team step runs the policy on ~15 robots: small convolutions that two torch threads
    barely speed up on an idle machine, while on a loaded one the threads wait on each
    other at every operator (measured on the shared 2-core machine with GeoGNN: 449
    against 25 ms per team step, and 1526 against 182 ms with both cores busy;
    ``benchmarks/eval_speed.py``). So torch runs with ``threads`` = 1
    per process by default, in this process for the duration of the call (restored
    afterwards) and in every worker. Use ``workers`` to use more cores.
Parallelism
    ``workers`` spawned processes each build the policy once per block of up to 25
    consecutive maps; results are gathered in map order, so they do not depend on
    ``workers``. A named policy (a string) is rebuilt in each worker from its name. A
    policy *object* is sent to the workers by pickling it: each worker gets its own
    copy. An object that cannot be pickled (a lambda, a class defined in an
    interactive session, an open resource), or that a worker cannot unpickle (a class
    not importable there), makes the evaluation fall back to this one process, with a
    ``RuntimeWarning`` and a note in the result; the numbers are the same.
Progress
    One bar over maps that advances every team step (1/``max_cycles`` of a map per
    step, the rest of a map when it ends early), so it moves at least every few
    seconds; its ETA is the remaining maps at the rate observed so far (every map
    counts ``max_cycles`` steps, so early finishes do not inflate it). The postfix shows
    the maps done, their success rate and the wall time per team step.

Modules
    This one owns :func:`evaluate` and :class:`EvaluationResult`; the worlds and the
    in-process episode loop are :mod:`mrpp_agents.evaluation.worlds`, the worker pool and the
    progress bar :mod:`mrpp_agents.evaluation.workers`.
"""

from __future__ import annotations

import json
import os
import pickle
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import mrpp_env
from mrpp_agents.evaluation.workers import (
    BLOCK_MAPS,
    Block,
    PolicyTransferError,
    Progress,
    run_pool,
)
from mrpp_agents.evaluation.worlds import (
    evaluation_layouts,
    policy_env_config,
    run_on_layouts,
    wrap_safety,
)
from mrpp_agents.policies.output import PolicyOutputError
from mrpp_agents.policies.protocol import Policy
from mrpp_agents.policies.registry import PolicySpec, resolve_policy
from mrpp_agents.runs.runtime import check_device, torch_threads
from mrpp_env._util.validation import check_bool, check_choice, check_int
from mrpp_env.config import MAP_TYPES
from mrpp_env.metrics import EpisodeRecord, summarize

__all__ = [
    "EvaluationResult",
    "evaluate",
]

_OWNER = "evaluate"


@dataclass(frozen=True)
class EvaluationResult:
    """Pooled metrics (``summary``: name → value, ci_low, ci_high) and per-map records.

    ``safety`` says whether the safety layer was *applied* (False for the expert even
    when asked for: see ``notes``); ``workers`` and ``threads`` are what the run used.
    """

    policy: str
    map_type: str
    maps: int
    seed: int
    safety: bool
    summary: dict[str, dict[str, float]]
    records: list[EpisodeRecord]
    safety_requested: bool = True
    expert_labels: bool = False
    workers: int = 1
    threads: int | None = 1
    notes: tuple[str, ...] = field(default=())

    @property
    def execution(self) -> dict[str, int] | None:
        """The safety layer's counts summed over maps (every numeric field of the per-map
        ``execution`` reports; ``maps`` counts the reports); None without the layer."""
        reports = [r.execution for r in self.records if r.execution is not None]
        if not reports:
            return None
        keys = [k for k, v in reports[0].items() if isinstance(v, int)]
        return {"maps": len(reports), **{k: sum(int(r[k]) for r in reports) for k in keys}}

    def to_json(self) -> dict[str, Any]:
        execution = self.execution
        extra = {} if execution is None else {"execution": execution}
        return {
            "policy": self.policy,
            "map_type": self.map_type,
            "maps": self.maps,
            "seed": self.seed,
            "safety": self.safety,
            "safety_requested": self.safety_requested,
            "expert_labels": self.expert_labels,
            "workers": self.workers,
            "threads": self.threads,
            "notes": list(self.notes),
            "summary": self.summary,
            **extra,
            "per_map": [
                {
                    "reached": r.reached.tolist(),
                    "path_length": r.path_length.tolist(),
                    "expert_length": r.expert_length.tolist(),
                    "collisions": r.collisions.tolist(),
                    "reach_step": r.reach_step.tolist(),
                    "steps": r.steps,
                    **_revisit_fields(r),
                    **({} if r.execution is None else {"execution": r.execution}),
                }
                for r in self.records
            ],
        }

    def table(self) -> str:
        safety = "on" if self.safety else "off"
        lines = [f"policy {self.policy}, {self.map_type} maps, seed {self.seed}, safety {safety}"]
        lines += [f"note: {note}" for note in self.notes]
        lines.append(f"{'metric':<28} {'value':>10}   95% CI over {self.maps} maps")
        for name, m in self.summary.items():
            lines.append(
                f"{name:<28} {m['value']:>10.4f}   [{m['ci_low']:.4f}, {m['ci_high']:.4f}]"
            )
        ex = self.execution
        if ex is not None:
            lines.append(
                f"safety layer: {ex['changed']} of {ex['decisions']} decisions changed, "
                f"{ex['held_free']} of them safe in hindsight, {ex['stopped']} turned into stop; "
                f"{ex['deadlocked_robots']} robots deadlocked in {ex['deadlock_groups']} groups"
            )
        return "\n".join(lines)


def _label(policy: PolicySpec, resolved: Policy) -> str:
    if isinstance(policy, (str, os.PathLike)):
        return str(policy)
    return getattr(resolved, "name", None) or type(resolved).__name__


def evaluate(
    policy: PolicySpec,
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
    threads: int | None = 1,
    expert_labels: bool | None = None,
) -> EvaluationResult:
    """Evaluate ``policy`` on ``maps`` seeded worlds of ``map_type`` (15 robots by default).

    Args:
        policy: what to run (module docstring, "Policies").
        map_type: "simple" or "complex".
        maps: number of worlds (map ``m`` is the same for every policy of this seed).
        seed: evaluation seed (>= 0).
        safety: run inside the safety layer (never the expert; module docstring).
        workers: processes (results do not depend on it).
        gif: write ``episode_{k}.gif`` of the first ``gif`` maps into ``out``.
        out: folder for ``evaluation.json`` (and the GIFs).
        base_config: env parameters other than the map type (default ``EnvConfig()``);
            a policy trained with extra map channels adds their fields
            (:func:`~mrpp_agents.evaluation.worlds.policy_env_config`).
        device: where a trained network runs (``cuda`` needs a CUDA build and GPU).
        progress: show the progress bar.
        threads: torch threads per process (default 1; None leaves torch's setting).
        expert_labels: compute the expert's labels into ``infos`` (default: only for a
            policy whose ``uses_expert_labels`` is True).

    Raises:
        ValueError: a bad argument, naming it (``evaluate.maps must be ...``), or a
            policy that cannot be resolved.
        PolicyOutputError: (a ``ValueError``) the policy returned something the
            protocol does not allow (:mod:`mrpp_agents.policies.output`: not a dict, a live
            agent missing, an unknown agent, bad scores or actions); the message names
            the spec (when ``policy`` is one), the policy's class and method, the agent
            and the value.
    """
    check_choice(_OWNER, "map_type", map_type, MAP_TYPES)
    for name, value, low in (("maps", maps, 1), ("seed", seed, 0), ("workers", workers, 1)):
        check_int(_OWNER, name, value, low)
    check_int(_OWNER, "gif", gif, 0)
    if threads is not None:
        check_int(_OWNER, "threads", threads, 1)
    check_bool(_OWNER, "safety", safety)
    if expert_labels is not None:
        check_bool(_OWNER, "expert_labels", expert_labels)
    if gif and out is None:
        raise ValueError(f"evaluate.gif={gif} needs an output folder (out / --out)")
    check_device(device, f"{_OWNER}.device")
    config = (base_config or mrpp_env.EnvConfig()).replace(map_type=map_type)
    resolved = resolve_policy(policy, config, device)
    config = policy_env_config(resolved, config)  # e.g. a run's trail_length
    labels = resolved.uses_expert_labels if expert_labels is None else expert_labels
    config = config.replace(expert_labels=labels)
    runner, applied, note = wrap_safety(resolved, config, safety)
    notes = [note] if note else []
    label = _label(policy, resolved)

    spec, payload = (str(policy), None) if isinstance(policy, (str, os.PathLike)) else (None, None)
    used = workers
    if workers > 1 and maps > 1 and spec is None:
        try:
            payload = pickle.dumps(resolved)
        except Exception as error:
            used = 1
            notes.append(_fallback_note(error))
            warnings.warn(notes[-1], RuntimeWarning, stacklevel=2)
    size = max(1, min(BLOCK_MAPS, -(-maps // max(1, used))))
    blocks = [
        Block(k, spec, payload, config, seed, first, min(size, maps - first), safety, device)
        for k, first in enumerate(range(0, maps, size))
    ]
    bar = Progress(maps, config.max_cycles, label, progress)
    try:
        records = None
        if used > 1 and len(blocks) > 1:
            try:
                records = run_pool(blocks, used, threads, bar)
            except PolicyTransferError as error:
                used = 1
                notes.append(_fallback_note(error))
                warnings.warn(notes[-1], RuntimeWarning, stacklevel=2)
        if records is None:
            used = 1
            layouts = evaluation_layouts(config, maps, seed)
            with torch_threads(threads):
                records = run_on_layouts(runner, config, layouts, bar.step, bar.episode)
        bar.complete()
    except PolicyOutputError as error:
        if not isinstance(policy, (str, os.PathLike)):
            raise  # a policy object's error already names its class
        raise _named(error, str(policy)) from error
    finally:
        bar.close()
    result = EvaluationResult(
        policy=label,
        map_type=map_type,
        maps=maps,
        seed=seed,
        safety=applied,
        summary=summarize(records, seed=seed),
        records=records,
        safety_requested=safety,
        expert_labels=labels,
        workers=used,
        threads=threads,
        notes=tuple(notes),
    )
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "evaluation.json").write_text(json.dumps(result.to_json(), indent=1) + "\n")
        if gif:
            with torch_threads(threads):
                _write_gifs(runner, config, seed, min(gif, maps), out)
    return result


def _revisit_fields(record: EpisodeRecord) -> dict[str, Any]:
    """``per_map``'s revisit counts and the map's revisit rate (when recorded)."""
    if record.revisits is None or record.robot_steps is None:
        return {}
    rates = record.revisit_rate
    return {
        "revisits": record.revisits.tolist(),
        "robot_steps": record.robot_steps.tolist(),
        "revisit_rate": float(np.nanmean(rates)) if np.isfinite(rates).any() else None,
    }


def _named(error: PolicyOutputError, spec: str) -> PolicyOutputError:
    """``error`` prefixed with the spec the policy was named by (``policy 'my.py:team':
    team function 'team' returned ...``)."""
    return PolicyOutputError(f"policy {spec!r}: {error.owner}", error.problem)


def _fallback_note(error: BaseException) -> str:
    return (
        f"the policy object could not be sent to worker processes ({error}); "
        "evaluated in this one process instead (same results, one core)"
    )


def _write_gifs(policy: Policy, config: mrpp_env.EnvConfig, seed: int, count: int, out: Path):
    env = mrpp_env.parallel_env(config, render_mode="rgb_array")
    for k, layout in enumerate(evaluation_layouts(config, count, seed)):
        policy.reset()
        mrpp_env.save_episode_gif(env, out / f"episode_{k}.gif", policy, options={"layout": layout})
