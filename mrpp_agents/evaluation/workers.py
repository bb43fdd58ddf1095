"""The worker processes of an evaluation and its progress bar.

:func:`run_pool` runs :class:`Block` s (up to :data:`BLOCK_MAPS` consecutive maps, the
policy built once per block from its name or unpickled from its bytes) in ``spawn``
processes that end with their parent, and gathers the records in map order; the
workers report every team step and episode through a queue to :class:`Progress`, the
bar that :func:`mrpp_agents.evaluation.closed_loop.evaluate` also advances in-process
(:mod:`mrpp_agents.evaluation.closed_loop`, "Parallelism" and "Progress").
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
import queue as queue_module
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

import mrpp_env
from mrpp_agents.evaluation.worlds import evaluation_layouts, run_on_layouts, wrap_safety
from mrpp_agents.policies.protocol import Policy
from mrpp_agents.policies.registry import resolve_policy
from mrpp_env.metrics import EpisodeRecord
from mrpp_env.processes import end_with_parent

BLOCK_MAPS = 25
"""Most maps one worker runs per task (the policy is built once per block)."""


class PolicyTransferError(RuntimeError):
    """A policy object could not be sent to (unpickled in) a worker process."""


@dataclass(frozen=True)
class Block:
    """One worker task: ``count`` maps from ``first`` of the evaluation with ``seed``."""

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


def _block_policy(block: Block) -> Policy:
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


def _run_block(block: Block) -> list[EpisodeRecord]:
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


class Progress:
    """The evaluation's bar: fractional maps, advanced per team step
    (:mod:`mrpp_agents.evaluation.closed_loop`, "Progress")."""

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


def run_pool(
    blocks: list[Block], workers: int, threads: int | None, progress: Progress
) -> list[EpisodeRecord]:
    """The records of every block, in block order, from ``workers`` spawned processes
    with ``threads`` torch threads each; a worker's exception is re-raised here
    (:class:`PolicyTransferError` when it could not unpickle the policy)."""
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
