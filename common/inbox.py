"""What a node receives: its subscriptions' FIFOs, drained in batches by the node's own thread, and the messages
ready for it (those the link model delayed too).

A node waits by blocking on the FIFO whose message it awaits; a timer rings that FIFO with a local-only sample at
the deadline (at most RING_CAP_S away), so no wait outlives its deadline or a stop request.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from common.messages import Message
from common.transport import Fifo

PUMP_BATCH = 1000             # messages one pump hands on before the loop gets its turn again
RING_CAP_S = 0.2              # a node blocked on a FIFO is woken at least this often (stop requests, housekeeping)


class Receiver(Protocol):
    """The node a subscription's samples are checked and counted by (common.node.Node)."""

    def receive(self, source: Source, key: str, payload: bytes) -> None: ...


@dataclass
class Received:
    """A decoded, validated message and the key it came on."""

    key: str
    message: Any
    to: int | None = None     # set on a bundle's row the link delayed (it is not drawn again): the hosted row it
                              # is for (an agent host's), or the row's UAV (the world's); None: not delayed


@dataclass
class Source:
    """One subscription: its FIFO, the message type it carries, and the node whose checks and counts apply;
    `structs`: it delivers the checked structs of the compiled codec (fields as lists), not message objects."""

    fifo: Fifo
    cls: type[Message]
    node: Receiver
    check_sender: bool
    structs: bool = False


class Inbox:
    """What a node receives (or the nodes of one agent host, which share one): its subscriptions' FIFOs, which
    the node's own thread drains in batches and decodes (no Python callback, no thread woken per sample), and the
    messages ready for it, those the link model delayed too. To wait, that thread blocks on one FIFO, the one
    whose message it awaits (its `bell`), until a sample comes or a timer rings that FIFO at the deadline with a
    local sample of this process's own (a random token no other process can send)."""

    def __init__(self) -> None:
        self.sources: list[Source] = []
        self._takes: list[tuple[Source, Callable[[], tuple[str, bytes] | None]]] = []     # (source, its FIFO's take)
        self.ready: deque[Received] = deque()          # appended by the delay line's thread too (atomic)
        self.token = os.urandom(16)
        self._cond = threading.Condition()
        self._ring_at: tuple[float, Fifo] | None = None
        self._timer_wakes = math.inf                    # when the timer thread looks again
        self._timer: threading.Thread | None = None
        self._closing = False

    def next(self, timeout_s: float, bell: Source | None = None) -> Received | None:
        """The next message; if none is there, wait on `bell` (default: the first subscription) up to
        `timeout_s`, at most RING_CAP_S (a caller that waits longer calls again: stop requests are seen)."""
        if not self.ready:
            self._drain()
        if self.ready:
            return self.ready.popleft()
        if timeout_s <= 0 or not self.sources or self._closing:      # closed: its timer rings no more
            return None
        source = bell or self.sources[0]
        self._arm(time.monotonic() + min(timeout_s, RING_CAP_S), source.fifo)
        sample = source.fifo.wait()
        with self._cond:
            self._ring_at = None
        if sample is not None:
            self._take(source, *sample)
        self._drain()
        return self.ready.popleft() if self.ready else None

    def push(self, item: Received) -> None:
        """Hand a message to the node's thread from another thread (the delay line), waking it if it waits."""
        self.ready.append(item)
        with self._cond:
            blocked = self._ring_at
        if blocked is not None:
            blocked[1].ring(self.token)

    def add(self, source: Source) -> None:
        self.sources.append(source)
        self._takes.append((source, source.fifo.take))

    def _drain(self) -> None:
        """Up to PUMP_BATCH samples of each subscription: a flooded one cannot starve the others. Most FIFOs are
        empty at most rounds (a host has one per hosted UAV), so an empty one costs one call, not a loop set up
        per FIFO."""
        for source, take in self._takes:
            sample = take()
            taken = 0
            while sample is not None:
                self._take(source, *sample)
                taken += 1
                if taken == PUMP_BATCH:
                    break
                sample = take()

    def _take(self, source: Source, key: str, payload: bytes) -> None:
        if payload != self.token:
            source.node.receive(source, key, payload)

    def _arm(self, at: float, fifo: Fifo) -> None:
        with self._cond:
            self._ring_at = (at, fifo)
            if self._timer is None:
                self._timer = threading.Thread(target=self._ring_when_due, name="prl-ring", daemon=True)
                self._timer.start()
            elif at < self._timer_wakes:            # else the timer looks again before it is due anyway
                self._cond.notify()

    def _ring_when_due(self) -> None:
        with self._cond:
            while not self._closing:
                if self._ring_at is None:
                    self._timer_wakes = math.inf
                    self._cond.wait()
                    continue
                at, fifo = self._ring_at
                wait = at - time.monotonic()
                if wait > 0:
                    self._timer_wakes = at
                    self._cond.wait(wait)
                    continue
                self._ring_at = None
                fifo.ring(self.token)       # a local put: into the FIFO the node's thread blocks on

    def close(self) -> None:
        with self._cond:
            self._closing = True
            self._cond.notify()
