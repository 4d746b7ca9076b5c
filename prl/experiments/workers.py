"""Where the experiments run: worker processes of this machine or a Dask distributed cluster, one interface for
both (`LocalBackend`, `DaskBackend`, `backend_of`), and `run_pool`, which runs a list of tasks on one with progress.

A task function runs in a worker and may call `report(count)` as it completes run-cycles; on local workers the
counts reach `on_progress(done, total)` as they come, on Dask each task counts when it is done. Results come back
in task order and do not depend on the backend or the worker count (run i of every column is seeded seed + i).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import re
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Protocol

import numpy as np

from common.errors import RuntimeFailure, ScenarioError

POLL_S = 0.2                # how often run_pool looks for finished tasks and progress
SCHEDULER_ADDRESS = re.compile(r"^(tcp|tls)://(\[[0-9a-fA-F:]+\]|[A-Za-z0-9.-]+):[0-9]{1,5}$")
_progress_queue: Any = None


def _init_worker(progress_queue: Any) -> None:
    global _progress_queue
    _progress_queue = progress_queue


def report(count: int) -> None:
    """Tell the parent that `count` more run-cycles are done (a no-op outside local workers)."""
    if _progress_queue is not None:
        _progress_queue.put(count)


def seed_chunks(first_seed: int, runs: int, jobs: int) -> list[list[int]]:
    """Seeds first_seed .. first_seed + runs - 1 in about `jobs` batches of consecutive seeds."""
    seeds = [first_seed + i for i in range(runs)]
    return [c.tolist() for c in np.array_split(np.array(seeds), max(1, min(jobs, runs)))]


def call(fn: Callable[..., Any], *args: Any) -> Any:
    """fn(*args): a task that names its function, for pools of mixed tasks."""
    return fn(*args)


class Backend(Protocol):
    workers: int                    # tasks it runs at once

    def describe(self) -> str: ...

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any: ...

    def reported(self) -> int:
        """Run-cycles the tasks reported since the last call."""
        ...

    def cancel(self, futures: list[Any]) -> None: ...

    def close(self) -> None: ...


class LocalBackend:
    """Worker processes of this machine (spawned; no network)."""

    def __init__(self, workers: int):
        ctx = mp.get_context("spawn")
        self.workers = workers
        self.progress: Any = ctx.Queue()
        self.pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                                        initargs=(self.progress,))

    def describe(self) -> str:
        return f"{self.workers} local worker processes"

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        return self.pool.submit(fn, *args)

    def reported(self) -> int:
        count = 0
        while True:
            try:
                count += self.progress.get_nowait()
            except queue.Empty:
                return count

    def cancel(self, futures: list[Any]) -> None:
        for future in futures:
            future.cancel()

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


class DaskBackend:
    """A Dask distributed cluster, by its scheduler's address (workers retry a lost worker's tasks). Its workers
    need this package installed and read nothing from this machine's disk."""

    def __init__(self, address: str, timeout_s: float = 30.0):
        from distributed import Client
        if not SCHEDULER_ADDRESS.match(address):
            raise ScenarioError(f"--scheduler {address}: expected tcp://HOST:PORT (or tls://HOST:PORT)")
        try:
            self.client = Client(address, timeout=timeout_s)
        except OSError as exc:
            raise RuntimeFailure(f"--scheduler {address}: cannot reach the Dask scheduler ({exc})") from None
        self.workers = max(1, sum(w.get("nthreads", 0) for w in self._workers().values()))

    def _workers(self) -> dict[str, Any]:
        return self.client.scheduler_info().get("workers", {})

    def describe(self) -> str:
        workers = self._workers()
        threads = sum(w.get("nthreads", 0) for w in workers.values())
        assert self.client.scheduler is not None        # a client made with an address has it
        return f"Dask cluster {self.client.scheduler.address}: {len(workers)} workers, {threads} threads"

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        return self.client.submit(fn, *args, pure=False)

    def reported(self) -> int:
        return 0

    def cancel(self, futures: list[Any]) -> None:
        self.client.cancel(futures)

    def close(self) -> None:
        self.client.close()


def default_workers() -> int:
    return os.cpu_count() or 1


def backend_of(scheduler: str | None, workers: int | None) -> Backend:
    """The Dask cluster at `scheduler`, else `workers` local processes (default: one per core)."""
    return DaskBackend(scheduler) if scheduler else LocalBackend(workers or default_workers())


def run_pool(fn: Callable[..., Any], tasks: Sequence[tuple[Any, ...]], backend: Backend, total: int,
             on_progress: Callable[[int, int], None] | None = None, weights: Sequence[float] | None = None,
             on_result: Callable[[int, Any], None] | None = None) -> list[Any]:
    """fn(*task) for every task on `backend`; results in task order, each also given to on_result(i, result) as it
    comes. Progress is the run-cycles the tasks reported, or, where they cannot report (Dask), the `weights` of the
    tasks done (by default an equal share of `total`). A failed task or Ctrl-C cancels the rest."""
    weights = list(weights) if weights is not None else [total / max(len(tasks), 1)] * len(tasks)
    pending = {backend.submit(fn, *task): i for i, task in enumerate(tasks)}
    results: list[Any] = [None] * len(tasks)
    reported = finished = 0.0
    try:
        while pending:
            done = [f for f in pending if f.done()]
            for future in done:
                i = pending.pop(future)
                results[i] = future.result()
                finished += weights[i]
                if on_result:
                    on_result(i, results[i])
            reported += backend.reported()
            if on_progress:
                on_progress(min(int(max(reported, finished)), total), total)
            if pending and not done:
                time.sleep(POLL_S)
    except BaseException:
        backend.cancel(list(pending))
        raise
    if on_progress:
        on_progress(total, total)
    return results
