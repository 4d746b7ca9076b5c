"""The zenoh edge shared by the node.py files (the only place besides nodes, recorder and supervisor
that imports zenoh; the model never does): configs from deploy/zenoh/, sessions, publishers with headers and
sequence numbers, validated subscriptions that drop and count bad input, liveliness and stats.

Configs come only from the json5 files in deploy/zenoh (shipped as `common.zenoh_configs`) plus endpoint
overrides; multicast scouting and gossip stay off and clients listen nowhere. Every subscription is a
zenoh FIFO of undecoded samples that the node's own thread drains in batches and decodes with the compiled
codec (`Inbox`): no Python callback and no thread wake-up per message. A node waits by blocking on the FIFO
whose message it awaits; a timer rings that FIFO with a local-only sample at the deadline (at most 0.2 s
away), so no wait outlives its deadline or a stop request. Liveliness changes stay callbacks (they are rare).
"""

from __future__ import annotations

import heapq
import itertools
import json
import logging
import math
import os
import re
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import zenoh

from common import keys
from common.config import LinkConfig
from common.errors import PrlError, RuntimeFailure
from common.messages import Limits, Message, MessageError, NodeStats
from common.transport import Fifo, Handle, Publisher, Transport, ring_key

log = logging.getLogger("prl.bus")

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic)/(\[[0-9a-fA-F:]+\]|[A-Za-z0-9.-]+):([0-9]{1,5})$")
BAD_INPUT_LOG_INTERVAL_S = 5.0
CONNECT_ATTEMPTS = 30
PUMP_BATCH = 1000             # messages one pump hands on before the loop gets its turn again
FIFO_CAPACITY = 1 << 16       # samples a subscription queues for the node before it holds back their senders
RING_CAP_S = 0.2              # a node blocked on a FIFO is woken at least this often (stop requests, housekeeping)


class EndpointError(PrlError):
    """An endpoint that is not `proto/host:port`."""


class ConnectError(RuntimeFailure):
    """The router could not be reached."""


class CredentialsError(PrlError):
    """The secure profile's certificates or passwords are missing."""


def check_endpoint(endpoint: str, secure: bool = False) -> str:
    m = _ENDPOINT.match(endpoint)
    if not m or not 0 < int(m.group(3)) < 65536:
        raise EndpointError(f"endpoint {endpoint!r}: expected proto/host:port, e.g. {DEFAULT_ENDPOINT}")
    if secure and m.group(1) != "tls":
        raise EndpointError(f"endpoint {endpoint!r}: the secure profile needs tls/ endpoints")
    return endpoint


def load_config(role: str, listen: list[str] | None = None, connect: list[str] | None = None,
                certs: Path | None = None, identity: str = "") -> zenoh.Config:
    """The deploy/zenoh/{role}.json5 config with explicit listen/connect endpoints applied; with `certs`
    (a folder made by make_certs.sh) the secure profile deploy/zenoh/secure/{role}.json5, with `identity`'s
    certificate, key and password (the router's: "router")."""
    package = "common.zenoh_configs.secure" if certs is not None else "common.zenoh_configs"
    config = zenoh.Config.from_json5(resources.files(package).joinpath(f"{role}.json5").read_text())
    if listen is not None:
        config.insert_json5("listen/endpoints", json.dumps([check_endpoint(e, certs is not None) for e in listen]))
    if connect is not None:
        config.insert_json5("connect/endpoints", json.dumps([check_endpoint(e, certs is not None) for e in connect]))
    if certs is not None:
        _apply_credentials(config, role, Path(certs).resolve(), "router" if role == "router" else identity)
    return config


def _apply_credentials(config: zenoh.Config, role: str, certs: Path, identity: str) -> None:
    files = {"ca": certs / "ca.pem", "cert": certs / f"{identity}.pem", "key": certs / f"{identity}.key",
             "password": certs / f"{identity}.password"}
    if role == "router":
        files["users"] = certs / "users.txt"
    missing = [str(p) for p in files.values() if not p.is_file()]
    if missing:
        raise CredentialsError(f"secure profile for {identity!r}: missing {', '.join(missing)} "
                               f"(make them with deploy/zenoh/make_certs.sh {certs})")
    tls = "transport/link/tls"
    config.insert_json5(f"{tls}/root_ca_certificate", json.dumps(str(files["ca"])))
    sides = ("listen", "connect") if role == "router" else ("connect",)
    for side in sides:
        config.insert_json5(f"{tls}/{side}_certificate", json.dumps(str(files["cert"])))
        config.insert_json5(f"{tls}/{side}_private_key", json.dumps(str(files["key"])))
    login = {"user": identity, "password": files["password"].read_text().strip()}
    if role == "router":
        login["dictionary_file"] = str(files["users"])
        grant_agents(config, [line.split(":", 1)[0] for line in files["users"].read_text().splitlines() if line])
    config.insert_json5("transport/auth/usrpwd", json.dumps(login))


UAV_PUBLISHED = ("prl/*/uav/{k}/cmd", "prl/*/uav/{k}/beacon", "prl/*/uav/{k}/learning", "prl/*/stats/agent/{k}",
                 "prl/*/alive/agent/{k}")
"""What the process carrying UAV k may put or declare a token on (the router's access control)."""


def grant_agents(config: zenoh.Config, identities: list[str]) -> None:
    """Add to the router's access control one rule, subject and policy per agent identity: `agent-K` may publish
    for UAV K only, an agent host `host-SPEC` for exactly the UAVs of SPEC (keys.identity_of)."""
    acl = "access_control"
    rules, subjects, policies = (json.loads(config.get_json(f"{acl}/{part}")) for part in
                                 ("rules", "subjects", "policies"))
    everyone = next(p for p in policies if p["id"] == "everyone")
    for name in identities:
        uavs = keys.uavs_of_identity(name, MAX_GRANTED_UAV)
        if uavs is None:
            continue
        rules.append({"id": name, "permission": "allow", "flows": ["ingress"], "messages": ["put", "liveliness_token"],
                      "key_exprs": [expr.format(k=k) for k in uavs for expr in UAV_PUBLISHED]})
        subjects.append({"id": name, "cert_common_names": [name], "usernames": [name]})
        policies.append({"id": name, "rules": [name], "subjects": [name]})
        everyone["subjects"].append(name)
    for part, value in (("rules", rules), ("subjects", subjects), ("policies", policies)):
        config.insert_json5(f"{acl}/{part}", json.dumps(value))


MAX_GRANTED_UAV = 1_000_000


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
        # knows: 85 us a sample beside 1000 publishers of sibling keys, 5 us once its key is declared (BENCHMARKS.md)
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


@dataclass
class Received:
    """A decoded, validated message and the key it came on."""

    key: str
    message: Any
    to: int | None = None     # the hosted UAV (row) a delayed beacon is for; None: as the key says


@dataclass
class Source:
    """One subscription: its FIFO, the message type it carries, and the node whose checks and counts apply;
    `structs`: it delivers the checked structs of the compiled codec (fields as lists), not message objects."""

    fifo: Fifo
    cls: type[Message]
    node: Node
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
        empty at most rounds (a host has one per hosted UAV), so an empty one costs one call: 137 us a round over
        502 of them, against 360 us for a loop per FIFO."""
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


class Node:
    """One node on the bus: publish with headers, subscribe with validation, liveliness, stats. Runs on a
    Transport (a zenoh session is wrapped in ZenohTransport; common.transport.MemoryTransport needs no router).
    A context manager: `with Node(...) as node:` closes it in order."""

    def __init__(self, session: Any, run: str, role: str, ident: int | str, limits: Limits,
                 link: LinkConfig | None = None, link_rng: Any = None, inbox: Inbox | None = None,
                 owns_transport: bool = True):
        self.transport = session if isinstance(session, Transport) else ZenohTransport(session)
        self.owns_transport = owns_transport    # False: nodes of one agent host share its session
        self.link = link if link is not None and link.impaired else None
        self.link_rng = link_rng
        self.link_lost = 0
        self._delayed: list[tuple[float, int, Received]] = []
        self._tiebreak = itertools.count()
        self._closing = False
        self.run = keys.check_run(run)
        self.role, self.ident = role, ident
        self.sender = f"{role}-{ident}" if role != "world" else "world"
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
        if self.link is not None and (self.link.delay_s > 0 or self.link.jitter_s > 0):
            threading.Thread(target=self._deliver_delayed, name="prl-delay-line", daemon=True).start()

    def announce(self) -> None:
        """Declare this node's liveliness token. Call it last, once every subscription is declared: peers
        start talking to a node as soon as they see its token."""
        self._declared.append(self.transport.token(keys.alive(self.run, self.role, self.ident)))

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
        try:
            msg = cls.wire(payload, self.limits) if source.structs else cls.decode(payload, self.limits)
            if msg.run != self.run:
                raise MessageError(f"run {msg.run!r} is not this run")
            expected = keys.sender_of(key)
            if source.check_sender and expected is not None and msg.sender != expected:
                raise MessageError(f"sender {msg.sender!r} may not publish on this key")
        except MessageError as exc:
            self.reject(key, str(exc))
            return
        with self._lock:
            self.msgs_in += 1
            delay = self._impair(key) if self.link is not None else 0.0
            if delay is None:
                return
            if delay > 0:
                self._delay_locked(Received(key, msg), delay)
                return
        self.inbox.ready.append(Received(key, msg))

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
            return self._impair(key)

    def _impair(self, key: str) -> float | None:
        """The link model for one received message on a UAV key: None if it is lost, else its delay (s)."""
        parsed = keys.parse_uav(key)
        if parsed is None or parsed[2] == "learning":
            return 0.0
        link, rng = self.link, self.link_rng
        heard = 1.0 - link.loss
        if parsed[2] == "beacon":
            heard *= 1.0 - link.beacon_loss
        if rng.random() >= heard:
            self.link_lost += 1
            return None
        return max(0.0, link.delay_s + (rng.uniform(-link.jitter_s, link.jitter_s) if link.jitter_s else 0.0))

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

    # -- stats and shutdown ----------------------------------------------------------------------
    def publish_stats(self, state: str, step: int, sim_time: float, steps_per_s: float, reward: float,
                      also: Node | None = None, policy_errors: int = 0) -> None:
        """Publish NodeStats; its `sent` counts the messages put on each key before this one. `also`: a node whose
        received, dropped and lost counts are added (the subscriptions an agent host shares among its UAVs)."""
        extra = (also.msgs_in, also.dropped, also.link_lost) if also is not None else (0, 0, 0)
        self.publish_plain(keys.stats(self.run, self.role, self.ident), NodeStats, step, sim_time, {
            "role": self.role, "state": state, "msgs_in": self.msgs_in + extra[0], "msgs_out": self.msgs_out,
            "dropped": self.dropped + extra[1], "link_lost": self.link_lost + extra[2],
            "steps_per_s": float(max(steps_per_s, 0.0)), "reward": float(reward) if reward == reward else 0.0,
            "sent": self.sent, "policy_errors": policy_errors})       # encoded at once: `sent` needs no copy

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


def direct(callback: Callable[[Any], None]) -> Any:
    """Run `callback` on zenoh's receiving thread (zenoh-python's default hands every sample to an extra
    Python thread first: one more thread wake-up per message): the benchmarks' bare round trips."""
    return zenoh.handlers.Callback(callback, indirect=False)


MAX_LOG_KEY = 120
CLOSE_LINGER_S = 0.25
