"""What every node process does the same way: logging to stderr, a stop event set by SIGINT/SIGTERM, dying with
the supervisor, a lower thread priority, its garbage collector's thresholds, and the limits of supervised processes
(restarts, the recorder's drain)."""

from __future__ import annotations

import _thread
import gc
import logging
import os
import signal
import sys
import threading

GC_THRESHOLDS = (100_000, 50, 100)
"""A node's garbage collector thresholds. Python's default, (700, 10, 10), runs a young collection every 700
container allocations, and a node makes a few containers per message (a decoded message's lists), thousands of
messages a cycle. At 1000 UAVs these thresholds took 7-12 % off the world's, the hosts' and the recorder's CPU
(`prl bench lockstep team1000 --record`, BENCHMARKS.md). Reference counting still frees at once everything that
is not in a cycle; only cyclic garbage waits longer."""


def tune_gc() -> None:
    gc.set_threshold(*GC_THRESHOLDS)


def setup_logging(name: str, level: int = logging.INFO) -> logging.Logger:
    logging.basicConfig(stream=sys.stderr, level=level,
                        format=f"%(asctime)s {name} %(levelname)s %(message)s", datefmt="%H:%M:%S")
    logging.getLogger("zenoh").setLevel(logging.CRITICAL)
    return logging.getLogger(f"prl.{name}")


def stop_on_signals() -> threading.Event:
    """An event set on SIGINT or SIGTERM, so the node's loop ends and closes everything in order.

    The handler sets it from a thread of its own, once: setting it inside the handler could deadlock (the
    handler runs in the main thread, which may be holding the event's lock in `wait`), and signals come
    repeatedly (the parent-death signal is sent again each time the dying supervisor's next thread exits)."""
    stop = threading.Event()
    fired: list[bool] = []

    def on_signal(*_: object) -> None:
        if not fired:
            fired.append(True)
            _thread.start_new_thread(stop.set, ())
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    return stop


def lower_thread_priority(priority: str) -> None:
    """Lower the calling thread's CPU priority (threads it starts later inherit it; others keep theirs): "idle"
    runs it only on CPU time nothing else wants (Linux SCHED_IDLE; nice 19 where that is not available), "low"
    is nice 10, "normal" changes nothing."""
    if priority == "idle" and hasattr(os, "SCHED_IDLE"):
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    elif priority in ("idle", "low"):
        os.nice(19 if priority == "idle" else 10)   # Linux: per thread


MAX_RESTARTS = 5            # restarts of a crashed process before the supervisor gives up
DRAIN_LIMIT_S = 300.0       # how long a stopping recorder may take to write what it still holds

PARENT_ENV = "PRL_SUPERVISOR_PID"
PR_SET_PDEATHSIG = 1


def die_with_parent() -> None:
    """In a process the supervisor started (its PID in $PRL_SUPERVISOR_PID): get SIGTERM when the supervisor
    dies, even by SIGKILL (Linux PR_SET_PDEATHSIG), so the node stops as on SIGTERM and nothing outlives it.
    Checked right after it is set: if the supervisor is already gone, the signal is raised at once."""
    parent = os.environ.get(PARENT_ENV)
    if not parent or not sys.platform.startswith("linux"):
        return
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
    if str(os.getppid()) != parent:     # the supervisor died before the signal was armed
        os.kill(os.getpid(), signal.SIGTERM)
