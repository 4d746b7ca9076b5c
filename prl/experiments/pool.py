"""Batches of runs on local worker processes, with progress: the engine of the experiments.

A task function runs in a spawned worker and calls `report(count)` as it completes run-cycles; `run_pool`
submits every task, forwards the counts to `on_progress(done, total)` and returns the results in task order.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

_progress_queue: Any = None


def _init_worker(progress_queue: Any) -> None:
    global _progress_queue
    _progress_queue = progress_queue


def report(count: int) -> None:
    """Tell the parent that `count` more run-cycles are done (a no-op outside a pool)."""
    if _progress_queue is not None:
        _progress_queue.put(count)


def seed_chunks(first_seed: int, runs: int, jobs: int) -> list[list[int]]:
    """Seeds first_seed .. first_seed + runs - 1 in about `jobs` batches of consecutive seeds."""
    seeds = [first_seed + i for i in range(runs)]
    return [c.tolist() for c in np.array_split(np.array(seeds), max(1, min(jobs, runs)))]


def call(fn: Callable[..., Any], *args: Any) -> Any:
    """fn(*args): a task that names its function, for pools of mixed tasks."""
    return fn(*args)


def run_pool(fn: Callable[..., Any], tasks: Sequence[tuple[Any, ...]], jobs: int, total: int,
             on_progress: Callable[[int, int], None] | None = None) -> list[Any]:
    """fn(*task) for every task on `jobs` worker processes; results in task order."""
    ctx = mp.get_context("spawn")
    progress_queue = ctx.Queue()
    done = 0
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_init_worker,
                             initargs=(progress_queue,)) as pool:
        futures = [pool.submit(fn, *task) for task in tasks]
        while not all(f.done() for f in futures):
            try:
                done += progress_queue.get(timeout=0.2)
            except queue.Empty:
                pass
            if on_progress:
                on_progress(min(done, total), total)
        results = [f.result() for f in futures]
    if on_progress:
        on_progress(total, total)
    return results
