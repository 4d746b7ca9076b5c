"""Zenoh sessions for the nodes: opening one (retrying while the router is unreachable), reliable blocking
publishers, and `ZenohTransport`, the `common.transport.Transport` every node process runs on.

Every subscription is a zenoh FIFO of undecoded samples that the node's own thread drains (`common.inbox`): no
Python callback and no thread wake-up per message. Liveliness changes stay callbacks (they are rare).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import zenoh

from common.errors import RuntimeFailure
from common.transport import Fifo, Handle, Publisher, Transport, ring_key

log = logging.getLogger("prl.bus")

CONNECT_ATTEMPTS = 30


class ConnectError(RuntimeFailure):
    """The router could not be reached."""


def open_session(config: zenoh.Config, what: str, stop: threading.Event, attempts: int = CONNECT_ATTEMPTS) -> Any:
    """Open a session, retrying with a clear message while the router is unreachable."""
    for attempt in range(1, attempts + 1):
        try:
            return zenoh.open(config)
        except zenoh.ZError as exc:
            log.warning("%s: cannot reach the router (%s); retrying (%d/%d)", what, str(exc)[:120], attempt, attempts)
            if stop.wait(min(0.2 * attempt, 2.0)):
                break
    raise ConnectError(f"{what}: could not reach the zenoh router after {attempts} attempts")


def declare_blocking_publisher(session: Any, key: str) -> Any:
    """A reliable publisher that holds the caller back rather than drop (commands, sensors, replays)."""
    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                     reliability=zenoh.Reliability.RELIABLE)


def try_open(config: zenoh.Config) -> Any | None:
    """A session, or None when the router does not answer yet (readiness of a router is that it accepts one)."""
    try:
        return zenoh.open(config)
    except zenoh.ZError:
        return None


class ZenohTransport(Transport):
    """The Transport of a zenoh session (what every node process runs on)."""

    def __init__(self, session: Any):
        self.session = session

    @staticmethod
    def _handle(entity: Any) -> Handle:
        def undeclare() -> None:
            try:
                entity.undeclare()
            except zenoh.ZError:     # already gone with its session
                pass
        return Handle(undeclare)

    def publisher(self, key: str) -> Publisher:
        pub = declare_blocking_publisher(self.session, key)
        return Publisher(pub.put, self._handle(pub).undeclare)

    def subscribe_fifo(self, key_expr: str, capacity: int, expected: Sequence[str] = ()) -> Fifo:
        # zenoh routes a sample on a key this session has not declared by matching it against every key the session
        # knows, many times slower beside many sibling publishers than once its key is declared (`prl bench zenoh`)
        declared = [self.session.declare_keyexpr(key) for key in expected]
        sub = self.session.declare_subscriber(key_expr, zenoh.handlers.FifoChannel(capacity))
        fifo = sub.handler       # kept: after the undeclare, what it holds can still be taken
        rung, local = ring_key(key_expr), zenoh.Locality.SESSION_LOCAL

        def take() -> tuple[str, bytes] | None:
            try:
                sample = fifo.try_recv()
            except zenoh.ZError:        # undeclared and emptied
                return None
            return None if sample is None else (str(sample.key_expr), sample.payload.to_bytes())

        def wait() -> tuple[str, bytes] | None:
            try:                        # zenoh releases the GIL while it waits, and runs signal handlers
                sample = fifo.recv()
            except zenoh.ZError:
                return None
            return str(sample.key_expr), sample.payload.to_bytes()

        def ring(payload: bytes) -> None:
            try:
                self.session.put(rung, payload, allowed_destination=local)
            except zenoh.ZError:        # the session is closing
                pass
        def undeclare() -> None:
            self._handle(sub).undeclare()
            for key in declared:
                try:
                    self.session.undeclare(key)
                except zenoh.ZError:
                    pass
        return Fifo(take, wait, ring, undeclare)

    def token(self, key: str) -> Handle:
        return self._handle(self.session.liveliness().declare_token(key))

    def watch_liveliness(self, key_expr: str, on_change: Callable[[str, bool], None]) -> Handle:
        def on_sample(sample: Any) -> None:
            on_change(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)
        return self._handle(self.session.liveliness().declare_subscriber(key_expr, on_sample, history=True))

    def queryable(self, key: str, reply: Callable[[], bytes]) -> Handle:
        def on_query(query: Any) -> None:
            with query:
                query.reply(key, reply())
        return self._handle(self.session.declare_queryable(key, on_query))

    def query(self, key: str, timeout_s: float) -> Iterator[bytes]:
        for reply in self.session.get(key, timeout=timeout_s):
            if reply.ok is not None:
                yield reply.ok.payload.to_bytes()

    def close(self) -> None:
        self.session.close()


def direct(callback: Callable[[Any], None]) -> Any:
    """Run `callback` on zenoh's receiving thread (zenoh-python's default hands every sample to an extra
    Python thread first: one more thread wake-up per message): the benchmarks' bare round trips."""
    return zenoh.handlers.Callback(callback, indirect=False)
