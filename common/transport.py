"""What a node needs of its pub/sub layer, and an in-memory one that needs no router.

`Transport` is the interface `common.node.Node` runs on: zenoh's (`common.zenoh_session.ZenohTransport`) in every process,
or `MemoryTransport` on a `MemoryHub` shared by nodes in one process, so the world's and the agents' clocks can
be run and tested without a router (tests/test_memory_bus.py). Key expressions follow zenoh's: chunks split by
"/", `*` one chunk, `**` any number of chunks.
"""

from __future__ import annotations

import itertools
import queue
import threading
from collections.abc import Callable, Iterator, Sequence


class Handle:
    """Something declared (a publisher, subscriber, token, queryable) that can be undeclared, once or more."""

    def __init__(self, undeclare: Callable[[], None] = lambda: None):
        self._undeclare = undeclare
        self._done = False

    def undeclare(self) -> None:
        if not self._done:
            self._done = True
            self._undeclare()


class Publisher(Handle):
    def __init__(self, put: Callable[[bytes], None], undeclare: Callable[[], None] = lambda: None):
        super().__init__(undeclare)
        self.put = put


class Fifo(Handle):
    """One subscription's queue of undecoded samples, which the node's own thread takes in batches: `take` the
    next (key, payload) or None; `wait` blocks until there is one (None once undeclared and empty); `ring` puts a
    sample of this process's only, on a key of the subscription, so a blocked `wait` returns (a deadline)."""

    def __init__(self, take: Callable[[], tuple[str, bytes] | None], wait: Callable[[], tuple[str, bytes] | None],
                 ring: Callable[[bytes], None], undeclare: Callable[[], None]):
        super().__init__(undeclare)
        self.take, self.wait, self.ring = take, wait, ring


def ring_key(key_expr: str) -> str:
    """A key in `key_expr` that none of ours is (its wildcards filled with "ring"): where a node rings itself."""
    return "/".join("ring" if chunk in ("*", "**") else chunk for chunk in key_expr.split("/"))


class Transport:
    """The pub/sub operations a node uses. Data comes through FIFOs the node's own thread drains; only liveliness
    changes and queries call back, on the transport's own thread."""

    def publisher(self, key: str) -> Publisher:
        raise NotImplementedError

    def subscribe_fifo(self, key_expr: str, capacity: int, expected: Sequence[str] = ()) -> Fifo:
        """Queue every put on `key_expr` (up to `capacity`; a full FIFO holds its senders back, it never drops);
        undeclared, it takes no new samples, and what it holds can still be taken. `expected` names the keys that
        will come on a wildcard `key_expr`, for a transport that routes declared keys faster."""
        raise NotImplementedError

    def token(self, key: str) -> Handle:
        """A liveliness token, alive until undeclared or the transport closes."""
        raise NotImplementedError

    def watch_liveliness(self, key_expr: str, on_change: Callable[[str, bool], None]) -> Handle:
        """Call on_change(key, alive) for every token on `key_expr`, existing ones included."""
        raise NotImplementedError

    def queryable(self, key: str, reply: Callable[[], bytes]) -> Handle:
        raise NotImplementedError

    def query(self, key: str, timeout_s: float) -> Iterator[bytes]:
        """The replies of the queryables on `key` within `timeout_s`."""
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError


def matches(key_expr: str, key: str) -> bool:
    """Whether `key` is in the key expression `key_expr` (`*`: one chunk, `**`: any number of chunks)."""
    return _match(key_expr.split("/"), key.split("/"))


def _match(pattern: list[str], chunks: list[str]) -> bool:
    if not pattern:
        return not chunks
    head, rest = pattern[0], pattern[1:]
    if head == "**":
        return any(_match(rest, chunks[i:]) for i in range(len(chunks) + 1))
    return bool(chunks) and (head == "*" or head == chunks[0]) and _match(rest, chunks[1:])


class MemoryHub:
    """The shared medium of MemoryTransports in one process: delivers every put to every matching subscriber,
    synchronously on the publisher's thread (as zenoh's direct callbacks run on its receiving thread)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._ids = itertools.count()
        self._subs: dict[int, tuple[str, Callable[[str, bytes], None]]] = {}
        self._watchers: dict[int, tuple[str, Callable[[str, bool], None]]] = {}
        self._tokens: dict[int, tuple[str, object]] = {}
        self._queryables: dict[int, tuple[str, Callable[[], bytes]]] = {}

    def put(self, key: str, payload: bytes) -> None:
        with self._lock:
            targets = [cb for expr, cb in self._subs.values() if matches(expr, key)]
        for cb in targets:
            cb(key, payload)

    def add(self, table: str, entry: tuple) -> Handle:
        ident = next(self._ids)
        with self._lock:
            getattr(self, table)[ident] = entry
        return Handle(lambda: self._remove(table, ident))

    def _remove(self, table: str, ident: int) -> None:
        with self._lock:
            entry = getattr(self, table).pop(ident, None)
        if table == "_tokens" and entry is not None:
            self._announce(entry[0], False)

    def add_token(self, key: str, owner: object) -> Handle:
        handle = self.add("_tokens", (key, owner))
        self._announce(key, True)
        return handle

    def _announce(self, key: str, alive: bool) -> None:
        with self._lock:
            watchers = [cb for expr, cb in self._watchers.values() if matches(expr, key)]
        for cb in watchers:
            cb(key, alive)

    def watch(self, key_expr: str, on_change: Callable[[str, bool], None]) -> Handle:
        handle = self.add("_watchers", (key_expr, on_change))
        with self._lock:
            existing = [key for key, _ in self._tokens.values() if matches(key_expr, key)]
        for key in existing:
            on_change(key, True)
        return handle

    def replies(self, key: str) -> list[bytes]:
        with self._lock:
            replies = [reply for expr, reply in self._queryables.values() if matches(key, expr)]
        return [reply() for reply in replies]


class MemoryTransport(Transport):
    """One node's connection to a MemoryHub."""

    def __init__(self, hub: MemoryHub):
        self.hub = hub
        self._handles: list[Handle] = []

    def _keep(self, handle: Handle) -> Handle:
        self._handles.append(handle)
        return handle

    def publisher(self, key: str) -> Publisher:
        return Publisher(lambda payload: self.hub.put(key, payload))

    def subscribe_fifo(self, key_expr: str, capacity: int, expected: Sequence[str] = ()) -> Fifo:
        fifo: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
        handle = self._keep(self.hub.add("_subs", (key_expr, lambda k, p: fifo.put((k, p)))))
        rung = ring_key(key_expr)

        def take() -> tuple[str, bytes] | None:
            try:
                return fifo.get_nowait()
            except queue.Empty:
                return None
        return Fifo(take, fifo.get, lambda payload: fifo.put((rung, payload)), handle.undeclare)

    def token(self, key: str) -> Handle:
        return self._keep(self.hub.add_token(key, self))

    def watch_liveliness(self, key_expr: str, on_change: Callable[[str, bool], None]) -> Handle:
        return self._keep(self.hub.watch(key_expr, on_change))

    def queryable(self, key: str, reply: Callable[[], bytes]) -> Handle:
        return self._keep(self.hub.add("_queryables", (key, reply)))

    def query(self, key: str, timeout_s: float) -> Iterator[bytes]:
        return iter(self.hub.replies(key))

    def close(self) -> None:
        """Undeclare everything still declared: its tokens vanish, as a closed zenoh session's do."""
        for handle in reversed(self._handles):
            handle.undeclare()
        self._handles.clear()
