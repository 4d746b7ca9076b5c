"""CPU time and resident memory of a mission's processes, sampled from /proc while it runs (Linux): where a
cycle's CPU goes, and how much memory each process needs."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, cast

TICKS_PER_S = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
MARGIN_S = 0.25     # samples this close to the mission's start or end are left out (start-up, shutdown)


def stat_file(pid: int, thread: int | None = None) -> str:
    """The /proc stat file of a process (all its threads), or of one of its threads (the main one: `thread=pid`)."""
    return f"/proc/{pid}/stat" if thread is None else f"/proc/{pid}/task/{thread}/stat"


def drain_timed(fifo: Any, count: int, timeout_s: float, handle: Callable[[Any], object] = lambda _: None,
                ) -> tuple[int, float]:
    """Take `count` samples from a zenoh FIFO (or give up after `timeout_s`), `handle` each; the samples taken and
    this process's CPU seconds from the first sample on (the benchmarks' receivers)."""
    got, started, deadline = 0, None, time.monotonic() + timeout_s
    while got < count and time.monotonic() < deadline:
        sample = fifo.try_recv()
        if sample is None:
            time.sleep(0.0005)
            continue
        if started is None:
            started = time.process_time()
        handle(sample)
        got += 1
    return got, time.process_time() - (started or time.process_time())


PAGE_BYTES = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


def rss_mb(stat: str) -> float | None:
    """Resident memory (MB) of the process a /proc stat file belongs to, or None if it is gone."""
    try:
        with open(stat.rsplit("/", 1)[0] + "/statm", "rb") as f:
            return int(f.read().split()[1]) * PAGE_BYTES / 1e6
    except OSError:
        return None


def cpu_s(stat: str) -> float | None:
    """User + system CPU seconds so far in a /proc stat file, or None if its process is gone."""
    try:
        with open(stat, "rb") as f:
            fields = f.read().rpartition(b")")[2].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / TICKS_PER_S      # utime, stime (fields 14, 15 of stat)


@dataclass
class CpuSampler:
    """Samples the CPU seconds of named processes (or threads: name -> `stat_file`) every `interval_s` on a thread
    of its own."""

    stats: dict[str, str]
    interval_s: float = 0.1
    samples: list[tuple[float, dict[str, float | None]]] = field(default_factory=list)
    peak_rss_mb: dict[str, float] = field(default_factory=dict)     # per process (not thread): the largest seen
    _stop: threading.Event = field(default_factory=threading.Event)

    def __enter__(self) -> CpuSampler:
        self._thread = threading.Thread(target=self._run, name="cpu-sampler", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.samples.append((time.monotonic(), {name: cpu_s(stat) for name, stat in self.stats.items()}))
            for name, stat in self.stats.items():
                if "/task/" not in stat and (rss := rss_mb(stat)) is not None:
                    self.peak_rss_mb[name] = max(rss, self.peak_rss_mb.get(name, 0.0))
            self._stop.wait(self.interval_s)

    def per_cycle_us(self, start: float, end: float, cycles_per_s: float) -> dict[str, float]:
        """Each one's CPU per cycle (µs) between the first and last sample well inside [start, end] (monotonic times
        of the mission), and `cores_busy`: all processes together in cores; empty if that window is too short."""
        inside = [(t, cast(dict[str, float], cpu)) for t, cpu in self.samples if start + MARGIN_S <= t <= end - MARGIN_S
                  and all(v is not None for v in cpu.values())]          # complete samples only: no None
        if len(inside) < 2 or inside[-1][0] - inside[0][0] < 2 * self.interval_s:
            return {}
        (t0, first), (t1, last) = inside[0], inside[-1]
        span = t1 - t0
        used = {name: last[name] - first[name] for name in self.stats}
        out = {name: 1e6 * s / (span * cycles_per_s) for name, s in used.items()}
        out["cores_busy"] = sum(s for name, s in used.items() if "/task/" not in self.stats[name]) / span
        return out
