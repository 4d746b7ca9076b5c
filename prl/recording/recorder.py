"""The recorder (`prl record`): every message of a run, written to an MCAP file that Foxglove opens as it is.

Subscribes: prl/{run}/** (everything, undecoded) and liveliness prl/{run}/alive/**
Queries:    prl/{run}/world/info (the world's scenario, start time and host), until it answers
Publishes:  prl/{run}/stats/recorder/0 (NodeStats)

Channels: one per key, topic = the key, JSON encoding, the message type's JSON schema; the derived
channels registered in prl/recording/derived.py (run-independent names, so one Foxglove layout fits every
recording: `/scene`, `/tf`, `/plot/uav/{k}`); `/alive` (liveliness changes) and `/invalid` (messages
that failed validation, with the reason).

Its parts are listed in prl/recording/__init__.py; this module checks, counts and drains. After a stop request
the recorder writes its whole backlog (`drain_until_quiet`). log_time is simulated time (the world's start +
sim_time), publish_time the sender's clock. Chunks are flushed every `FLUSH_INTERVAL_S`, so SIGKILL loses that
much and what was still queued; SIGINT/SIGTERM finish the file with its summary. Sequence numbers are checked as messages
arrive, and at the end the count each publisher reports having sent is compared with the count recorded, printed
and stored as metadata.
"""

from __future__ import annotations

import base64
import json
import logging
import os
import platform
import socket
import threading
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agent.labels import calibration_path
from common import keys
from common.config import Scenario, check_world_info
from common.errors import ExitCode, PrlError
from common.messages import (
    Bundle,
    Limits,
    Message,
    MessageError,
    NodeStats,
    Status,
    sent_counting_itself,
)
from common.node import Node, check_rows
from common.provenance import cpu_model, git_revision, numpy_simd, pkg_version, utc_stamp
from common.zenoh_config import load_config
from common.zenoh_session import ZenohTransport, open_session
from prl.recording.channels import TO_JSON, message_type, schema_bytes
from prl.recording.derived import CHANNELS, DerivedChannel, derived_from
from prl.recording.intake import ALIVE_EVENT, Intake
from prl.recording.writer import McapSequence, Split
from prl.runtime.lifecycle import DRAIN_LIMIT_S, lower_thread_priority

FLUSH_INTERVAL_S = 0.5
POLL_S = 0.01            # the recorder's main loop looks for new samples this often when idle
STALL_AFTER_S = 3.0
QUIET_S = 0.3
LISTEN_S = 2.0           # after a stop request, new samples are taken for at most this long
DRAIN_BATCH = 100        # samples written between progress reports while draining (a slow disk still reports)
INFO_RETRY_S = 1.0
STATS_INTERVAL_S = 1.0
MAX_INVALID_PAYLOAD = 4096
SLOW_DISK_ENV = "PRL_RECORD_DELAY_S"
"""Fault injection: seconds the recorder waits per message, a recorder slower than its mission (set at start;
nothing of it is in the per-message path unless it is set)."""


@dataclass(frozen=True)
class TypePlan:
    """How the recorder writes one message type: its channel's schema, the channels derived from it, and whether a
    message object is made (for those channels, and for stats and status, which the recorder reads)."""

    schema_name: str
    schema: bytes
    derived: list[DerivedChannel]
    builds_message: bool
    channels_seen: int          # derived channels registered when it was made: one registered since remakes it


def plan_of(cls: type[Message]) -> TypePlan:
    name = f"prl.{cls.TYPE}"
    derived = derived_from(cls)
    return TypePlan(name, schema_bytes(name), derived, bool(derived) or cls in (NodeStats, Status), len(CHANNELS))


@dataclass
class ChannelTally:
    """What arrived on one key: count, sequence gaps and repeats, and when it last arrived."""

    count: int = 0
    next_seq: int | None = None
    gaps: list[tuple[int, int]] = field(default_factory=list)   # (first missing, last missing)
    repeats: int = 0
    restarts: int = 0
    last_arrival: float = 0.0
    stalled: bool = False

    def see(self, seq: int, now: float) -> None:
        self.count += 1
        self.last_arrival = now
        self.stalled = False
        if self.next_seq is not None:
            if seq > self.next_seq:
                self.gaps.append((self.next_seq, seq - 1))
            elif seq == 0 and self.next_seq > 0:
                self.restarts += 1       # the publisher restarted and counts from 0 again
            elif seq < self.next_seq:
                self.repeats += 1
        self.next_seq = seq + 1


def _slowed(handle: Callable[[str, bytes, float], None], delay_s: float) -> Callable[[str, bytes, float], None]:
    def slowly(key: str, payload: bytes, arrival: float) -> None:
        time.sleep(delay_s)
        handle(key, payload, arrival)
    return slowly


class Recorder:
    def __init__(self, scenario: Scenario, node: Node, path: Path, stop: threading.Event, log: logging.Logger,
                 live: Any = None, split: Split = Split()):
        self.scenario, self.node, self.stop, self.log = scenario, node, stop, log
        self.run = node.run
        self.mcap = McapSequence(path, live, split)
        self.limits = Limits.of(scenario)
        self.tally: dict[str, ChannelTally] = defaultdict(ChannelTally)
        self.plans: dict[type, TypePlan] = {}
        self.reported: dict[str, dict[str, int]] = {}      # sender incarnation -> its last `sent`
        self.incarnation: dict[str, int] = defaultdict(int)
        self.last_stats: dict[str, NodeStats] = {}
        self.start_time: float | None = None
        self.sim_time = 0.0
        self.world_info: dict[str, Any] | None = None
        self.pending: list[tuple[str, bytes, float]] = []
        self.invalid = 0
        self.recorded = 0
        self.running = False
        self.started = time.time()
        slow_disk_s = float(os.environ.get(SLOW_DISK_ENV, 0) or 0)
        self._handle_one: Callable[[str, bytes, float], None] = \
            _slowed(self._handle, slow_disk_s) if slow_disk_s > 0 else self._handle
        self.intake = Intake(node)
        node.announce()
        self._write_run_metadata()

    # -- metadata -----------------------------------------------------------------------------------
    def _write_run_metadata(self) -> None:
        s = self.scenario
        meta = {"run": self.run, "scenario": s.name, "source": s.source, "scenario_toml": s.resolved_toml(),
                "scenario_fingerprint": s.fingerprint,
                "scenario_file_text": s.text, "seed": str(s.run.seed), "clock": s.run.clock,
                "policies": s.run.policies,
                "git_revision": git_revision(), "recorder_host": socket.gethostname(),
                "python": platform.python_version(), "recorder_cpu": cpu_model(),
                "recorder_numpy_simd": " ".join(numpy_simd()["dispatched"]) or "none",
                **{f"version_{p}": pkg_version(p) for p in ("prl", "numpy", "eclipse-zenoh", "mcap", "msgpack")}}
        self.mcap.add_metadata("prl.run", meta)
        try:
            cal = calibration_path(s)
            now = time.time_ns()
            self.mcap.add_attachment(create_time=now, log_time=now, name=cal.name,
                                            media_type="application/json", data=cal.read_bytes())
        except PrlError as exc:
            self.log.warning("no calibration attachment: %s", exc)

    def _query_world_info(self) -> None:
        """Ask the world for its scenario and start time; refuse (MismatchError) another scenario's mission."""
        info = self.node.query_json(keys.world_info(self.run), 0.5)
        if info is None:
            return
        self.world_info = info
        self.mcap.add_metadata("prl.world", {k: str(v) for k, v in info.items()})
        check_world_info(self.scenario, info, "recorder")
        if self.start_time is None and isinstance(info.get("start_time"), (int, float)):
            self.start_time = float(info["start_time"])
            self._replay_pending()     # now, in arrival order, not at the end of the file
        self.log.info("world info received (world host %s)", info.get("host"))

    # -- the loop -----------------------------------------------------------------------------------
    def run_until_stopped(self) -> None:
        last_flush = last_info = last_stats = time.monotonic()
        self._query_world_info()
        while not self.stop.is_set():
            if not self._drain():
                self.stop.wait(POLL_S)
            now = time.monotonic()
            if self.world_info is None and now - last_info >= INFO_RETRY_S:
                last_info = now
                self._query_world_info()
            if now - last_flush >= FLUSH_INTERVAL_S:
                last_flush = now
                self.mcap.flush()
                self._check_stalls()
            if now - last_stats >= STATS_INTERVAL_S:
                last_stats = now
                self._publish_stats("recording")

    def drain_until_quiet(self, limit_s: float, quiet_s: float = QUIET_S, listen_s: float = LISTEN_S) -> bool:
        """After a stop request: keep recording until nothing has arrived for `quiet_s` (the publishers' final
        stats may still be on their way), for at most `listen_s`; then take no new samples and write everything
        still queued, for at most `limit_s`, publishing its progress in its stats (state "draining"). False if
        it stopped at the limit with messages still queued."""
        start = last_arrival = last_stats = time.monotonic()
        listening = True
        while True:
            now = time.monotonic()
            if listening and (now - last_arrival >= quiet_s or now - start >= listen_s):
                listening = False
                self.intake.close()     # what it holds can still be taken
            count = self._drain(limit=DRAIN_BATCH)
            if count:
                last_arrival = time.monotonic()
            elif not listening:
                return True
            else:
                time.sleep(POLL_S)
            if now - start >= max(limit_s, listen_s):
                self.log.error("stopped writing the backlog after %.0f s (the drain limit): the recording is "
                               "incomplete", limit_s)
                return False
            if now - last_stats >= STATS_INTERVAL_S:
                last_stats = now
                self._publish_stats("draining")

    def _publish_stats(self, state: str) -> None:
        """Stats with the recorded count as msgs_in; the state names a write error if one stopped the recording."""
        state = self.mcap.error or state
        self.node.msgs_in = self.recorded
        self.node.dropped = self.invalid
        self.node.publish_stats(state, 0, self.sim_time, 0.0, 0.0)

    def finish(self, drain: bool = True) -> dict[str, Any]:
        """Record what is still queued (unless `drain` is False: it gave up), compare counts, write the summary;
        returns the comparison."""
        while drain and self._drain():
            pass
        if self.pending:
            self.start_time = self.start_time or self.started
            self._replay_pending()
        comparison = self.compare_counts()
        self.mcap.finish({"prl.counts": {k: json.dumps(v) for k, v in comparison.items()}})
        return comparison

    def _drain(self, limit: int = 10_000) -> int:
        """Record the liveliness changes and up to `limit` samples waiting; returns how many there were."""
        count = 0
        for item in self.intake.take(limit):
            self._handle_one(*item)
            count += 1
        return count

    def _handle(self, key: str, payload: bytes, arrival: float) -> None:
        if self.start_time is None:
            self._learn_start_time(key, payload)
            if self.start_time is None:
                self.pending.append((key, payload, arrival))
                return
            self._replay_pending()
        self._record(key, payload, arrival)

    def _learn_start_time(self, key: str, payload: bytes) -> None:
        if message_type(key) is Status:
            try:
                self.start_time = Status.decode(payload, self.limits).start_time
            except MessageError:
                pass

    def _replay_pending(self) -> None:
        pending, self.pending = self.pending, []
        for item in pending:
            self._record(*item)

    def _log_time(self, sim_time: float) -> int:
        return round(((self.start_time or self.started) + sim_time) * 1e9)

    def _record(self, key: str, payload: bytes, arrival: float) -> None:
        if key == ALIVE_EVENT:
            self.mcap.write("/alive", "prl.Liveliness", schema_bytes("prl.Liveliness"),
                            json.loads(payload), self._log_time(self.sim_time), int(arrival * 1e9))
            return
        cls = message_type(key)
        try:
            if cls is None:
                raise MessageError("not a prl message key")
            wire = cls.wire(payload, self.limits)        # checked at C speed
            if wire.run != self.run:
                raise MessageError(f"run {wire.run!r} is not this run")
            if issubclass(cls, Bundle):
                check_rows(cls, key, wire.rows)
        except MessageError as exc:
            self._record_invalid(key, payload, str(exc), arrival)
            return
        self.tally[key].see(wire.seq, time.monotonic())
        self.recorded += 1
        sim_time = wire.sim_time
        if sim_time > self.sim_time:
            self.sim_time = sim_time
        log_time, publish_time = self._log_time(sim_time), int(wire.wall_time * 1e9)
        plan = self.plans.get(cls)
        if plan is None or plan.channels_seen != len(CHANNELS):
            plan = self.plans[cls] = plan_of(cls)
        self.mcap.write(key, plan.schema_name, plan.schema, TO_JSON(wire), log_time, publish_time, wire.seq)
        if not plan.builds_message:
            return                       # most messages: no message object is built at all
        msg = cls.of_wire(wire, self.limits)
        for channel in plan.derived:
            for topic, content in channel.derive(key, msg, log_time, self.scenario):
                self.mcap.write(topic, channel.schema_name, schema_bytes(channel.schema_name), content, log_time,
                                publish_time)
        if isinstance(msg, NodeStats):
            self._note_stats(key, msg)
        elif isinstance(msg, Status):
            self.running = msg.state == "running"

    def _record_invalid(self, key: str, payload: bytes, reason: str, arrival: float) -> None:
        self.invalid += 1
        content = {"key": key[:256], "reason": reason[:500], "size": len(payload),
                   "payload_b64": base64.b64encode(payload[:MAX_INVALID_PAYLOAD]).decode()}
        now = int(arrival * 1e9)
        self.mcap.write("/invalid", "prl.Invalid", schema_bytes("prl.Invalid"),
                        content, self._log_time(self.sim_time), now)

    def _note_stats(self, key: str, msg: NodeStats) -> None:
        previous = self.last_stats.get(msg.sender)
        if previous is not None and msg.seq < previous.seq:
            self.incarnation[msg.sender] += 1
        self.last_stats[msg.sender] = msg
        self.reported[f"{msg.sender}#{self.incarnation[msg.sender]}"] = sent_counting_itself(msg.sent, key)

    def _check_stalls(self) -> None:
        now = time.monotonic()
        for key, tally in self.tally.items():
            if self.running and tally.count >= 10 and not tally.stalled and now - tally.last_arrival > STALL_AFTER_S:
                tally.stalled = True
                self.log.warning("channel %s stalled: nothing for %.0f s after %d messages", key,
                                 now - tally.last_arrival, tally.count)

    def compare_counts(self) -> dict[str, dict[str, Any]]:
        """Per key: the count publishers report having sent, the count recorded, sequence gaps and repeats."""
        reported: dict[str, int] = defaultdict(int)
        for sent in self.reported.values():
            for key, count in sent.items():
                reported[key] += count
        out = {}
        for key in sorted(set(reported) | set(self.tally)):
            parts = keys.parse(key)
            if parts is None or parts.run != self.run:
                continue
            t = self.tally.get(key, ChannelTally())
            out[key] = {"reported": reported.get(key), "recorded": t.count, "gaps": t.gaps, "repeats": t.repeats,
                        "restarts": t.restarts}
        return out


def print_comparison(comparison: dict[str, dict[str, Any]], console: Any) -> bool:
    """Print the per-channel comparison; True when nothing was lost or repeated."""
    from rich.table import Table

    table = Table(title="recorded vs. reported by the publishers")
    for h in ("key", "reported", "recorded", "gaps", "repeats"):
        table.add_column(h, justify="left" if h == "key" else "right")
    clean = True
    for key, row in comparison.items():
        ok = row["reported"] in (None, row["recorded"]) and not row["gaps"] and not row["repeats"]
        clean &= ok
        table.add_row(key, "?" if row["reported"] is None else str(row["reported"]), str(row["recorded"]),
                      str(len(row["gaps"])), str(row["repeats"]), style=None if ok else "red")
    console.print(table)
    return clean


def default_path(out: Path, run: str) -> Path:
    """out/{run}-{UTC time}.mcap, never an existing file (a recorder restarted within the second gets -2...)."""
    stem = f"{run}-{utc_stamp()}"
    path, n = out / f"{stem}.mcap", 1
    while path.exists():
        n += 1
        path = out / f"{stem}-{n}.mcap"
    return path


def main(scenario: Scenario, run: str, connect: str, out: Path, stop: threading.Event, log: logging.Logger,
         live_host: str | None = None, live_port: int = 8765, certs: Path | None = None, priority: str = "low",
         drain_limit_s: float = DRAIN_LIMIT_S, split: Split = Split()) -> int:
    from rich.console import Console

    session = open_session(load_config("client", connect=[connect], certs=certs, identity="recorder"), "recorder",
                           stop)
    lower_thread_priority(priority)   # this thread records; zenoh's threads, already started, keep the lease alive
    node = Node(ZenohTransport(session), run, "recorder", 0, Limits.of(scenario))
    path = default_path(out, run)
    live = None
    if live_host is not None:
        from prl.recording.live import LiveView
        live = LiveView(live_host, live_port)
        print(f"LIVE ws://{live_host}:{live.server.port} (Foxglove: Open connection, Foxglove WebSocket)", flush=True)
    recorder = Recorder(scenario, node, path, stop, log, live, split)
    log.info("recording run %s to %s", run, path)
    print(f"RECORDING {path}", flush=True)
    drained = False
    try:
        recorder.run_until_stopped()
        drained = recorder.drain_until_quiet(drain_limit_s)
    finally:
        node.close()
        comparison = recorder.finish(drain=drained)
        if live is not None:
            live.stop()
    if recorder.mcap.error is not None:
        log.error("the recording stopped at a %s; %d messages after it were not written", recorder.mcap.error,
                  recorder.mcap.unwritten)
        return ExitCode.WRITE_FAILED
    clean = print_comparison(comparison, Console(stderr=True, width=160))
    files = ", ".join(map(str, recorder.mcap.paths))
    log.info("wrote %s (%s)", files, "nothing lost" if clean else "SOME MESSAGES MISSING, see the table")
    return ExitCode.OK if drained else ExitCode.INCOMPLETE
