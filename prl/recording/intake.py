"""The recorder's intake: every sample of the run, polled undecoded from the transport's FIFO (no Python thread
is woken per sample), and the liveliness changes, queued by zenoh's callback thread; taken in bounded batches."""

from __future__ import annotations

import json
import queue
import time
from collections.abc import Iterator

from common import keys
from common.node import Node

ALIVE_EVENT = "<liveliness>"  # queue marker: not a key, a liveliness change to record
FIFO_CAPACITY = 1 << 20       # samples zenoh queues for the recorder before it holds back their senders

Item = tuple[str, bytes, float]
"""(key or ALIVE_EVENT, payload, arrival Unix time)."""


class Intake:
    def __init__(self, node: Node, capacity: int = FIFO_CAPACITY):
        self.events: queue.SimpleQueue[Item] = queue.SimpleQueue()
        self.fifo = node.subscribe_polled(keys.everything(node.run), capacity)
        node.watch_liveliness(keys.all_alive(node.run), self._on_alive)

    def _on_alive(self, key: str, alive: bool) -> None:
        parsed = keys.parse_alive(key) or ("", "?", "?")
        self.events.put((ALIVE_EVENT, json.dumps(
            {"key": key, "role": parsed[1], "id": parsed[2], "alive": alive}).encode(), time.time()))

    def take(self, limit: int) -> Iterator[Item]:
        """Every liveliness change waiting, then samples up to `limit` items in all; a sample's arrival time is
        that of the batch (at most one poll late)."""
        count = 0
        while True:
            try:
                yield self.events.get_nowait()
            except queue.Empty:
                break
            count += 1
        now = time.time()
        while count < limit and (sample := self.fifo.take()) is not None:
            yield sample[0], sample[1], now
            count += 1

    def close(self) -> None:
        """Take no new samples; what the FIFO holds can still be taken."""
        self.fifo.undeclare()
