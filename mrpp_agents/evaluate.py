"""Closed-loop evaluation: run a policy on seeded worlds and report the paper's metrics.

Worlds
    Map ``m`` of an evaluation with seed ``s`` is ``generate_world(config,
    np.random.default_rng([s, EVAL_STREAM, m]))``. Data set worlds are drawn from
    ``default_rng([seed, dataset_id, w])`` with ``dataset_id`` in 0..3, so the two key
    sets never meet: no evaluation world is a training world, whatever the seeds. Every
    policy evaluated with the same seed and map type sees exactly the same worlds
    (paired comparisons).
Policies
    Anything :func:`mrpp_agents.registry.resolve_policy` accepts: ``"expert"``, a shipped
    pretrained name, a run directory, ``file.py:ATTR`` / ``module:ATTR``, a
    :class:`~mrpp_agents.policy.Policy` object (``scores(observations, graph, infos) ->
    {agent: (9,) scores}``) or a team function ``fn(observations, infos) -> {agent:
    action}``. Each map starts with ``policy.reset()``.
Safety layer
    With ``safety=True`` (the default, as in the paper's experiments) the policy runs
    inside :class:`~mrpp_agents.safety.SafeSequentialPolicy`, except

    * the expert (:class:`~mrpp_agents.policy.ExpertPolicy`), which is never wrapped: it
      is the reference row, as in the paper. It plans on the static map without its
      teammates, so it does collide with them; ``EvaluationResult.safety`` is then
      False and ``notes`` says so (also printed by :meth:`EvaluationResult.table`);
    * a policy that already is a ``SafeSequentialPolicy`` (not wrapped twice).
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
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing as mp
import os
import pickle
import queue as queue_module
import sys
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import mrpp_env
from mrpp_agents.policy import ExpertPolicy, Policy
from mrpp_agents.registry import PolicySpec, check_device, resolve_policy
from mrpp_agents.safety import SafeSequentialPolicy
from mrpp_env.config import MAP_TYPES
from mrpp_env.metrics import EpisodeRecord, summarize
from mrpp_env.processes import end_with_parent
from mrpp_env.validation import check_bool, check_choice, check_int

EVAL_STREAM = 100
"""Second entropy word of every evaluation world's generator (data sets use 0..3)."""

BLOCK_MAPS = 25
"""Most maps one worker runs per task (the policy is built once per block)."""

EXPERT_NOTE = (
    "the expert is never wrapped by the safety layer: it is the reference row (as in the "
    "paper) and plans without its teammates, so its collisions are counted as they happen"
)

_OWNER = "evaluate"


def evaluation_layouts(
    config: mrpp_env.EnvConfig, maps: int, seed: int = 0, first: int = 0
) -> list[mrpp_env.WorldLayout]:
    """Worlds ``first .. first+maps-1`` of the evaluation with ``seed``."""
    return [
        mrpp_env.generate_world(config, np.random.default_rng([seed, EVAL_STREAM, m]))
        for m in range(first, first + maps)
    ]


def wrap_safety(
    policy: Policy, config: mrpp_env.EnvConfig, safety: bool
) -> tuple[Policy, bool, str | None]:
    """``(policy to run, safety layer applied, note)`` for ``policy`` (see module docs)."""
    if not safety:
        return policy, False, None
    if isinstance(policy, ExpertPolicy):
        return policy, False, EXPERT_NOTE
    if isinstance(policy, SafeSequentialPolicy):
        return policy, True, None
    return SafeSequentialPolicy(policy, config), True, None


def build_policy(
    spec: PolicySpec, config: mrpp_env.EnvConfig, safety: bool = True, device: str = "cpu"
) -> Policy:
    """The policy named by ``spec`` (:func:`~mrpp_agents.registry.resolve_policy`), inside
    the safety layer when ``safety`` (never the expert)."""
    return wrap_safety(resolve_policy(spec, config, device), config, safety)[0]


@contextlib.contextmanager
def torch_threads(threads: int | None) -> Iterator[None]:
    """Run the block with ``torch.set_num_threads(threads)`` (restored afterwards).

    Does nothing when ``threads`` is None or torch was never imported (a numpy policy).
    """
    torch = sys.modules.get("torch")
    if threads is None or torch is None:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


class _Counted:
    """Team-policy wrapper that reports every executed team step to ``on_step``."""

    def __init__(self, policy: Policy, on_step: Callable[[], None]) -> None:
        self.policy = policy
        self.on_step = on_step

    def __call__(self, observations, infos):
        actions = self.policy(observations, infos)
        self.on_step()
        return actions


def run_on_layouts(
    policy: Policy,
    config: mrpp_env.EnvConfig,
    layouts: list[mrpp_env.WorldLayout],
    on_step: Callable[[], None] | None = None,
    on_episode: Callable[[EpisodeRecord], None] | None = None,
) -> list[EpisodeRecord]:
    """One episode of ``policy`` (reset before each) per world, in order, in this process.

    ``on_step()`` is called after every team step and ``on_episode(record)`` after every
    episode (progress reporting; both optional).
    """
    env = mrpp_env.parallel_env(config)
    runner = policy if on_step is None else _Counted(policy, on_step)
    records = []
    for layout in layouts:
        policy.reset()
        record = mrpp_env.run_episode(env, runner, options={"layout": layout}).record
        records.append(record)
        if on_episode is not None:
            on_episode(record)
    return records


# ------------------------------------------------------------------ worker processes


class PolicyTransferError(RuntimeError):
    """A policy object could not be sent to (unpickled in) a worker process."""


@dataclass(frozen=True)
class _Block:
    index: int
    spec: str | None  # a named policy, rebuilt in the worker
    payload: bytes | None  # or a pickled policy object
    config: mrpp_env.EnvConfig
    seed: int
    first: int
    count: int
    safety: bool
    device: str


_QUEUE: Any = None  # the worker's progress queue (set by _init_worker)
_REPORT_EVERY_S = 0.25


def _init_worker(parent: int, progress_queue: Any, threads: int | None) -> None:
    """Pool initializer: end with the parent process (``mrpp_env.processes``), keep the
    progress queue, set torch's threads."""
    global _QUEUE
    end_with_parent(parent)
    _QUEUE = progress_queue
    if threads is not None:
        import torch

        torch.set_num_threads(threads)


def _block_policy(block: _Block) -> Policy:
    if block.spec is not None:
        policy = resolve_policy(block.spec, block.config, block.device)
    else:
        try:
            policy = pickle.loads(block.payload)
        except Exception as error:
            raise PolicyTransferError(
                f"a worker process could not unpickle the policy ({type(error).__name__}: {error})"
            ) from None
    return wrap_safety(policy, block.config, block.safety)[0]


def _run_block(block: _Block) -> list[EpisodeRecord]:
    policy = _block_policy(block)
    layouts = evaluation_layouts(block.config, block.count, block.seed, block.first)
    pending = [0, time.monotonic()]

    def flush() -> None:
        if pending[0] and _QUEUE is not None:
            _QUEUE.put(("steps", pending[0]))
        pending[0], pending[1] = 0, time.monotonic()

    def on_step() -> None:
        pending[0] += 1
        if time.monotonic() - pending[1] >= _REPORT_EVERY_S:
            flush()

    def on_episode(record: EpisodeRecord) -> None:
        flush()
        if _QUEUE is not None:
            _QUEUE.put(("episode", record))

    return run_on_layouts(policy, block.config, layouts, on_step, on_episode)


# ------------------------------------------------------------------------- progress


class _Progress:
    """The evaluation's bar: fractional maps, advanced per team step (see module docs)."""

    def __init__(
        self, maps: int, max_cycles: int, label: str, enabled: bool, file: Any = None
    ) -> None:
        from tqdm.auto import tqdm

        self.max_cycles = max_cycles
        self.bar = tqdm(
            total=maps,
            desc=f"evaluate {label}",
            unit="map",
            disable=not enabled,
            file=file,
            bar_format="{l_bar}{bar}| {n:.1f}/{total_fmt} maps [{elapsed}<{remaining}{postfix}]",
        )
        self.steps = 0  # team steps of this map so far, per map not yet finished
        self.done: list[EpisodeRecord] = []
        self.started: float | None = None  # at the first step: excludes start-up time
        self.total_steps = 0

    def step(self, count: int = 1) -> None:
        if self.started is None:
            self.started = time.perf_counter()
        self.total_steps += count
        self.bar.update(count / self.max_cycles)

    def episode(self, record: EpisodeRecord) -> None:
        self.done.append(record)
        self.bar.update((self.max_cycles - record.steps) / self.max_cycles)
        reached = np.concatenate([r.reached for r in self.done])
        started = self.started or time.perf_counter()
        ms = 1e3 * (time.perf_counter() - started) / max(1, self.total_steps)
        self.bar.set_postfix_str(
            f"done={len(self.done)} sr={reached.mean():.3f} ms/step={ms:.0f}", refresh=False
        )

    def complete(self) -> None:
        """Every map is done (worker messages may still be in flight): show the total."""
        self.bar.n = self.bar.total
        self.bar.refresh()

    def close(self) -> None:
        self.bar.close()


def _run_pool(blocks, workers: int, threads, progress: _Progress) -> list[EpisodeRecord]:
    # spawn, not fork: a forked child of a process that has used torch's thread pool can
    # deadlock in its first torch op
    ctx = mp.get_context("spawn")
    progress_queue = ctx.Queue()
    pool = ctx.Pool(
        workers, initializer=_init_worker, initargs=(os.getpid(), progress_queue, threads)
    )
    try:
        tasks = [pool.apply_async(_run_block, (b,)) for b in blocks]

        def drain(timeout: float) -> None:
            try:
                while True:
                    kind, value = progress_queue.get(timeout=timeout)
                    timeout = 0.0
                    if kind == "steps":
                        progress.step(value)
                    else:
                        progress.episode(value)
            except queue_module.Empty:
                pass

        while not all(t.ready() for t in tasks):
            drain(0.2)
            for t in tasks:
                if t.ready() and not t.successful():
                    t.get()  # re-raises the worker's exception here
        records = [r for t in tasks for r in t.get()]
        drain(0.05)
        return records
    finally:
        pool.terminate()
        pool.join()


# --------------------------------------------------------------------------- result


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

    def to_json(self) -> dict[str, Any]:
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
        safety = "on" if self.safety else "off"
        lines = [f"policy {self.policy}, {self.map_type} maps, seed {self.seed}, safety {safety}"]
        lines += [f"note: {note}" for note in self.notes]
        lines.append(f"{'metric':<28} {'value':>10}   95% CI over {self.maps} maps")
        for name, m in self.summary.items():
            lines.append(
                f"{name:<28} {m['value']:>10.4f}   [{m['ci_low']:.4f}, {m['ci_high']:.4f}]"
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
        base_config: env parameters other than the map type (default ``EnvConfig()``).
        device: where a trained network runs (``cuda`` needs a CUDA build and GPU).
        progress: show the progress bar.
        threads: torch threads per process (default 1; None leaves torch's setting).
        expert_labels: compute the expert's labels into ``infos`` (default: only for a
            policy whose ``uses_expert_labels`` is True).

    Raises:
        ValueError: a bad argument, naming it (``evaluate.maps must be ...``), or a
            policy that cannot be resolved.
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
        _Block(k, spec, payload, config, seed, first, min(size, maps - first), safety, device)
        for k, first in enumerate(range(0, maps, size))
    ]
    bar = _Progress(maps, config.max_cycles, label, progress)
    try:
        records = None
        if used > 1 and len(blocks) > 1:
            try:
                records = _run_pool(blocks, used, threads, bar)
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
