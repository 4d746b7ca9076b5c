"""One node on the bus: publishing with headers and sequence numbers, subscribing with validation (bad input
dropped, counted and logged, never raised), liveliness, queries, stats, and the scenario's link model on what it
receives. Runs on any `common.transport.Transport`: zenoh's (`common.zenoh_session.ZenohTransport`) in every
process, or `MemoryTransport` with no router.
"""

from __future__ import annotations

import functools
import heapq
import itertools
import json
import logging
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import msgspec
import numpy as np

from common import keys
from common.config import LinkConfig
from common.inbox import PUMP_BATCH, Inbox, Received, Source
from common.link import LinkModel
from common.messages import Bundle, Limits, Message, MessageError, NodeStats
from common.transport import Fifo, Publisher, Transport

log = logging.getLogger("prl.bus")

BAD_INPUT_LOG_INTERVAL_S = 5.0
FIFO_CAPACITY = 1 << 16       # samples a subscription queues for the node before it holds back their senders


class Node:
    """One node on the bus: publish with headers, subscribe with validation, liveliness, stats. Runs on a
    Transport (zenoh's ZenohTransport, or common.transport.MemoryTransport, which needs no router).
    A context manager: `with Node(...) as node:` closes it in order."""

    def __init__(self, transport: Transport, run: str, role: str, ident: int | str, limits: Limits,
                 link: LinkConfig | None = None, link_rng: np.random.Generator | None = None, inbox: Inbox | None = None,
                 owns_transport: bool = True, sender: str | None = None):
        self.transport = transport
        self.owns_transport = owns_transport    # False: nodes of one agent host share its session
        if link is not None and link.impaired and link_rng is None:
            raise ValueError(f"{role}-{ident}: an impaired link needs its generator")
        self.link = LinkModel(link, link_rng) if link is not None and link.impaired and link_rng is not None else None
        self._delayed: list[tuple[float, int, Received]] = []
        self._tiebreak = itertools.count()
        self._closing = False
        self.run = keys.check_run(run)
        self.role, self.ident = role, ident
        self.sender = sender or (f"{role}-{ident}" if role != "world" else "world")
        self.limits = limits
        self.inbox = Inbox() if inbox is None else inbox     # shared by the nodes of one agent host
        self.msgs_in = 0
        self.msgs_out = 0
        self.dropped = 0
        self.sent: dict[str, int] = {}
        self._publishers: dict[str, Any] = {}
        self._declared: list[Any] = []
        self._last_bad_log: dict[str, float] = {}
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        if self.link is not None and self.link.delays:
            threading.Thread(target=self._deliver_delayed, name="prl-delay-line", daemon=True).start()

    def announce(self) -> None:
        """Declare this node's liveliness token. Call it last, once every subscription is declared: peers
        start talking to a node as soon as they see its token."""
        self._declared.append(self.transport.token(keys.alive(self.run, self.role, self.ident)))

    def declare_token(self, key: str) -> None:
        """Declare another liveliness token of this node's (an agent process's, for each UAV it carries)."""
        self._declared.append(self.transport.token(key))

    # -- publishing ------------------------------------------------------------------------------
    def publish(self, key: str, cls: type[Message], step: int, sim_time: float, **fields: Any) -> Message:
        """Build a message with this node's header and the key's next sequence number, and put it."""
        pub = self._publisher(key)
        seq = self.sent.get(key, 0)
        msg = cls(run=self.run, sender=self.sender, step=step, seq=seq, sim_time=sim_time,
                  wall_time=time.time(), **fields)
        pub.put(msg.encode())
        self.sent[key] = seq + 1
        self.msgs_out += 1
        return msg

    def publish_plain(self, key: str, cls: type[Message], step: int, sim_time: float, fields: dict[str, Any]) -> None:
        """`publish` with the fields already plain Python values (lists, not arrays; `Message.encode_row`): the
        same bytes, for nodes that make many messages at once from arrays."""
        put_all([self.prepare(key, cls, step, sim_time, fields)])

    def prepare(self, key: str, cls: type[Message], step: int, sim_time: float, fields: dict[str, Any],
                wall_time: float | None = None) -> tuple[Publisher, bytes]:
        """The publisher and bytes of the next message on `key` (its sequence number taken), for `put_all`."""
        return self.prepare_row(key, cls, step, sim_time, [fields[name] for name in cls.own_specs()], wall_time)

    def prepare_row(self, key: str, cls: type[Message], step: int, sim_time: float, values: Sequence[Any],
                    wall_time: float | None = None) -> tuple[Publisher, bytes]:
        """`prepare` with the fields as a row in their declared order (`Message.encode_row`)."""
        seq = self.sent.get(key, 0)
        payload = cls.encode_row((self.run, self.sender, step, seq, sim_time,
                                  time.time() if wall_time is None else wall_time), values)
        self.sent[key] = seq + 1
        self.msgs_out += 1
        return self._publisher(key), payload

    def _publisher(self, key: str) -> Publisher:
        pub = self._publishers.get(key)
        if pub is None:
            pub = self.transport.publisher(key)
            self._publishers[key] = pub
            self._declared.append(pub)
        return pub

    # -- subscribing -----------------------------------------------------------------------------
    def subscribe(self, key_expr: str, cls: type[Message], check_sender: bool = True,
                  expected: Sequence[str] = (), structs: bool = False) -> Source:
        """Receive `cls` messages on `key_expr` (`next`, `pump`): valid ones are delivered, the rest dropped,
        counted and logged. Returns the subscription, which a caller may name as the `bell` it waits on. Name in
        `expected` the keys a wildcard `key_expr` will bring: zenoh routes them many times faster. `structs`:
        deliver each message as its checked struct (the same fields, lists instead of arrays), for a node that reads
        a few fields of many messages (no arrays are built for it)."""
        source = Source(self.transport.subscribe_fifo(key_expr, FIFO_CAPACITY, expected), cls, self, check_sender,
                        structs)
        self._declared.append(source.fifo)
        self.inbox.add(source)
        return source

    def receive(self, source: Source, key: str, payload: bytes) -> None:
        """Check one sample of `source` (on the node's own thread) and make it ready, delay it or drop it."""
        cls = source.cls
        if keys.parse(key) is None:       # a key under a wildcard that is none of ours (e.g. a UAV id "abc")
            self.reject(key, "not a key of this run's topics")
            return
        try:
            msg = cls.wire(payload, self.limits) if source.structs else cls.decode(payload, self.limits)
            if msg.run != self.run:
                raise MessageError(f"run {msg.run!r} is not this run")
            expected = keys.sender_of(key)
            if source.check_sender and expected is not None and msg.sender != expected:
                raise MessageError(f"sender {msg.sender!r} may not publish on this key")
            if issubclass(cls, Bundle):
                check_rows(cls, key, msg.rows)
        except MessageError as exc:
            self.reject(key, str(exc))
            return
        with self._lock:
            self.msgs_in += 1
        self.inbox.ready.append(Received(key, msg))

    def through_link(self, item: Received) -> list[Any]:
        """The rows of a received bundle that this node's link model lets through now (`passes`, `Received.to`
        each row's UAV). A row that comes back delayed is passed as it is."""
        rows = item.message.rows
        if self.link is None or item.to is not None:
            return rows
        return [row for row in rows if self.passes(item, row, row.uav)]

    def passes(self, item: Received, row: Any, to: int) -> bool:
        """Whether one row of the bundle `item` reaches this node now through its link model: False if it is lost,
        or delayed (it comes back later as a bundle of that row alone, `Received.to` = `to`, not drawn again)."""
        delay = self.link_delay(item.key)
        if delay is None:
            return False
        if delay > 0:
            self.delay(Received(item.key, msgspec.structs.replace(item.message, rows=[row]), to=to), delay)
            return False
        return True

    def subscribe_polled(self, key_expr: str, capacity: int) -> Fifo:
        """Queue every sample on `key_expr`, undecoded, in the transport's FIFO of `capacity` samples (a full FIFO
        holds back the sender, it never drops), for a caller that takes them itself (the recorder)."""
        fifo = self.transport.subscribe_fifo(key_expr, capacity)
        self._declared.append(fifo)
        return fifo

    def watch_liveliness(self, key_expr: str, on_change: Callable[[str, bool], None]) -> None:
        """Call on_change(key, alive) for every token on `key_expr`, existing ones included."""
        self._declared.append(self.transport.watch_liveliness(key_expr, on_change))

    def declare_queryable(self, key: str, reply: Callable[[], bytes]) -> None:
        self._declared.append(self.transport.queryable(key, reply))

    def query_json(self, key: str, timeout_s: float) -> dict[str, Any] | None:
        """The first JSON object a queryable on `key` answers within `timeout_s`, or None."""
        for payload in self.transport.query(key, timeout_s):
            try:
                answer = json.loads(payload)
            except ValueError:
                continue
            if isinstance(answer, dict):
                return answer
        return None

    def link_delay(self, key: str) -> float | None:
        """This node's link model for a message on `key` it hears through another node's subscription (an agent
        host decodes beacons once for all its UAVs): None if it is lost, else its delay (s)."""
        if self.link is None:
            return 0.0
        with self._lock:
            return self.link.delay_of(key)

    def reject(self, key: str, reason: str) -> None:
        """Count a received message as dropped, logging it at most once per key every few seconds."""
        with self._lock:
            self.dropped += 1
            now = time.monotonic()
            short = key[:MAX_LOG_KEY]
            if now - self._last_bad_log.get(short, -1e9) >= BAD_INPUT_LOG_INTERVAL_S:
                self._last_bad_log[short] = now
                log.warning("%s: dropped a bad message on %s: %s (%d dropped so far)", self.sender, short,
                            reason[:200], self.dropped)

    def next(self, timeout_s: float, bell: Source | None = None) -> Received | None:
        """The next received message, or None after waiting up to `timeout_s` (see `Inbox.next`)."""
        return self.inbox.next(timeout_s, bell)

    def pump(self, timeout_s: float, handle: Callable[[Received], None], batch: int = PUMP_BATCH,
             bell: Source | None = None) -> int:
        """A node's event loop reads what it receives here: wait up to `timeout_s` on `bell` for a message, then
        hand it and those already there behind it (at most `batch`, so a flood cannot starve the loop) to
        `handle`. Returns how many were handled."""
        handled = 0
        item = self.inbox.next(timeout_s, bell)
        while item is not None:
            handle(item)
            handled += 1
            if handled >= batch:
                break
            item = self.inbox.next(0.0)
        return handled

    def delay(self, item: Received, delay_s: float) -> None:
        """Put `item` in the inbox after `delay_s` (the link's delay line)."""
        with self._lock:
            self._delay_locked(item, delay_s)

    def _delay_locked(self, item: Received, delay_s: float) -> None:
        heapq.heappush(self._delayed, (time.monotonic() + delay_s, next(self._tiebreak), item))
        self._wake.notify()

    def _deliver_delayed(self) -> None:
        """The link's delay line: move each delayed message to the inbox when its delay is over."""
        with self._wake:
            while not self._closing:
                if not self._delayed:
                    self._wake.wait(0.5)
                    continue
                wait = self._delayed[0][0] - time.monotonic()
                if wait > 0:
                    self._wake.wait(wait)
                    continue
                self.inbox.push(heapq.heappop(self._delayed)[2])

    @property
    def link_lost(self) -> int:
        """Messages the link model lost on receipt."""
        return self.link.lost if self.link is not None else 0

    # -- stats and shutdown ----------------------------------------------------------------------
    def publish_stats(self, state: str, step: int, sim_time: float, steps_per_s: float, reward: float,
                      policy_errors: int = 0, link_lost: int = 0, uavs: Sequence[Any] = ()) -> None:
        """Publish NodeStats; its `sent` counts the messages put on each key before this one. An agent process adds
        what its UAVs' link models lost (`link_lost`) and their counters (`uavs`, NodeStats rows)."""
        self.publish_plain(keys.stats(self.run, self.role, self.ident), NodeStats, step, sim_time, {
            "role": self.role, "state": state, "msgs_in": self.msgs_in, "msgs_out": self.msgs_out,
            "dropped": self.dropped, "link_lost": self.link_lost + link_lost,
            "steps_per_s": float(max(steps_per_s, 0.0)), "reward": float(reward) if reward == reward else 0.0,
            "sent": self.sent, "policy_errors": policy_errors, "uavs": list(uavs)})   # encoded at once: no copies

    def close(self, linger: bool = True) -> None:
        """Give the last puts time to leave, undeclare everything, then close the session if this node owns it
        (the order that never hangs). Without the linger, a put made just before close was sometimes never
        delivered; nodes sharing a session linger once, together (`close_all`)."""
        with self._wake:
            self._closing = True
            self._wake.notify()
        self.inbox.close()
        if linger and self.msgs_out:
            time.sleep(CLOSE_LINGER_S)
        for entity in reversed(self._declared):
            entity.undeclare()
        self._declared.clear()
        if self.owns_transport:
            self.transport.close()

    def __enter__(self) -> Node:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def check_rows(cls: type[Bundle], key: str, rows: list[Any]) -> None:
    """Every row of a bundle on `key` is about one of the UAVs the key names (its sender's), or MessageError."""
    carried = _carried(key)
    for i, row in enumerate(rows):
        if row.uav not in carried:
            raise MessageError(f"{cls.TYPE}.rows[{i}].uav: UAV {row.uav} is not one of this key's UAVs "
                               f"({keys.uav_spec(sorted(carried))})")


@functools.lru_cache(maxsize=keys.KEYS_CACHED)
def _carried(key: str) -> frozenset[int]:
    """The UAVs a bundle key names, as a set (made once per key: a host's key names hundreds)."""
    parts = keys.parse(key)
    return frozenset(parts.uavs) if parts is not None else frozenset()


def put_all(prepared: list[tuple[Publisher, bytes]]) -> None:
    """Put messages made beforehand (`Node.prepare`) back to back: zenoh batches puts that come back to back
    into shared frames, and sends each of the others alone."""
    for pub, payload in prepared:
        pub.put(payload)


def close_all(nodes: list[Node], transport: Transport) -> None:
    """Close nodes that share one transport (an agent host's): one linger for all, then the transport."""
    if any(node.msgs_out for node in nodes):
        time.sleep(CLOSE_LINGER_S)
    for node in nodes:
        node.close(linger=False)
    transport.close()


MAX_LOG_KEY = 120
CLOSE_LINGER_S = 0.25
