"""The agent's two clocks, as strategies of one event loop (`AgentHost.run`), over all the UAVs a process hosts.

The loop reads the inbox, keeps peers' beacons itself and hands each sensor message to the clock with its hosted
UAV's row (`on_sensors`); then it lets the clock act (`advance`). Each hosted UAV goes through its own cycles
exactly as a lone agent would; the clock hands the host the UAVs that are ready for the same step together, so
they decide in one batch. The clock tells the loop how long it may block on the inbox (`wait_s`) and whether a
cycle is still open (`idle`); `close` ends the open cycles when the agent stops.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np

from agent.beacons import BeaconBook
from agent.brain import Batch, SensorStruct
from common.config import Scenario
from common.keys import uav_spec
from common.observation import MOVE

MAX_WAIT_S = 0.1                # the loop wakes at least this often (housekeeping, stop requests)
ASYNC_BEACON_MAX_AGE = 2        # cycles: an older peer beacon no longer counts towards M_n
MAX_LISTED = 10                 # peers named in one warning



class ClockedUav(Protocol):
    """What a clock reads of one hosted UAV."""

    k: int                          # its id
    last_step: int                  # the newest cycle it sensed
    moved_at: int | None            # the cycle whose move it decided and has not closed yet


class ClockedHost(Protocol):
    """What a clock uses of the agent host it drives: the hosted UAVs, the liveliness and beacons it keeps, and the
    steps of a cycle (`sense`, `decide_move`, `decide_align`, `finish_cycle`)."""

    scenario: Scenario
    stop: threading.Event
    log: logging.Logger
    n: int                          # the team's size

    @property
    def uavs(self) -> Sequence[ClockedUav]: ...     # by row; read-only, so a host's list of its own UAV type fits

    book: BeaconBook                # peers' beacons: the newest cycle heard of each, per hosted UAV
    alive: np.ndarray               # (n + 1,) bool: the agents' liveliness, by UAV id
    alive_version: int              # counts liveliness changes
    own: np.ndarray                 # (rows, n + 1) bool: each row's own UAV id
    decision_delay_s: float

    def sense(self, row: int, msg: SensorStruct) -> None: ...

    def decide_move(self, batch: Batch) -> None: ...

    def decide_align(self, batch: Batch) -> None: ...

    def finish_cycle(self, batch: Batch, counted: np.ndarray) -> None: ...


class AgentClock(Protocol):
    """What the agent host's loop uses of its clock."""

    @property
    def idle(self) -> bool: ...

    def on_sensors(self, row: int, msg: SensorStruct) -> None: ...

    def wait_s(self) -> float: ...

    def awaits_sensors(self) -> int | None: ...

    def advance(self) -> None: ...

    def close(self) -> None: ...


class AgentLockstepClock:
    """Per hosted UAV: move on the move-phase sensors; on the align-phase sensors align, then wait for this cycle's
    beacon from every live peer of the cycle's team (or `run.lockstep_timeout_s`) before the reward closes the
    cycle. Sensor messages that come while it waits are taken in order after."""

    def __init__(self, host: ClockedHost):
        self.h = host
        self.queues: list[deque[SensorStruct]] = [deque() for _ in host.uavs]
        self.open: dict[int, tuple[SensorStruct, float]] = {}       # row -> (align message, beacon deadline)
        self.needs = np.zeros((len(host.uavs), host.n + 1), dtype=bool)    # the peers of each open cycle's team
        self.need_count = np.zeros(len(host.uavs), dtype=np.int64)    # of them, those alive when last counted
        self._counted_alive = -1                                           # the liveliness they were counted with
        self._checked: tuple[int, int] | None = None     # the beacons and liveliness the last check saw
        self._deadline = np.inf                                # the first wait to run out

    def on_sensors(self, row: int, msg: SensorStruct) -> None:
        self.queues[row].append(msg)

    @property
    def idle(self) -> bool:
        return not self.open and not any(self.queues)

    def wait_s(self) -> float:
        if not self.open:
            return MAX_WAIT_S
        return min(max(self._deadline - time.monotonic(), 0.0), MAX_WAIT_S)

    def awaits_sensors(self) -> int | None:
        """The last row waiting for sensors (no cycle open, none queued), or None: a cycle is open, beacons due."""
        if self.open:
            return None
        return next((i for i in range(len(self.queues) - 1, -1, -1) if not self.queues[i]), None)

    def advance(self) -> None:
        h = self.h
        while True:
            self._close_complete()
            ready = [i for i, q in enumerate(self.queues) if q and i not in self.open]
            if not ready:
                return
            batch = [(i, self.queues[i].popleft()) for i in ready]
            for i, msg in batch:
                h.sense(i, msg)
            moves = [(i, m) for i, m in batch if m.phase == MOVE]
            aligns = [(i, m) for i, m in batch if m.phase != MOVE]
            if moves:
                h.decide_move(moves)
            if aligns:
                h.decide_align(aligns)
                deadline = time.monotonic() + h.scenario.run.lockstep_timeout_s
                for i, m in aligns:
                    self.open[i] = (m, deadline)
                    self.needs[i, 1:] = True
                    self.needs[i, np.asarray(m.absent, dtype=np.int64) + 1] = False
                    self.needs[i, h.uavs[i].k] = False
                self._counted_alive = -1            # their live peers are counted at the next check
                self._deadline = min(self._deadline, deadline)
                self._checked = None                # a new open cycle is always checked

    def _close_complete(self) -> None:
        """Close the open cycles whose peers' beacons are all in, or whose wait is over (checked again only when
        a beacon or a liveliness change came since, a cycle opened, or a wait ran out)."""
        if not self.open:
            return
        h = self.h
        now = time.monotonic()
        state = (h.book.version, h.alive_version)
        if state == self._checked and now < self._deadline:
            return
        self._checked = state
        if len(h.uavs) == 1:           # a lone agent's open cycle: its few peers one by one, no array calls
            (i, (msg, deadline)), = self.open.items()
            heard = h.book.heard[i]
            gap = [k for k in np.flatnonzero(self.needs[i] & h.alive).tolist() if heard[k] < msg.step]
            if gap and now < deadline:
                return
            if gap:
                self._warn_late([i], [msg.step], [gap])
            done = np.array([i])
        else:
            rows = np.fromiter(self.open, dtype=np.int64, count=len(self.open))
            steps = np.array([self.open[i][0].step for i in rows])
            if now < self._deadline and self._none_can_close(rows, steps):
                return
            missing = self.needs[rows] & h.alive & (h.book.heard[rows] < steps[:, None])
            waiting = missing.any(axis=1)
            late = waiting & (np.array([self.open[i][1] for i in rows]) <= now)
            if late.any():
                self._warn_late(rows[late].tolist(), steps[late].tolist(),
                                [np.flatnonzero(gap).tolist() for gap in missing[late]])
            done = rows[~waiting | late]
        self._finish(done)
        self._deadline = min((d for _, d in self.open.values()), default=np.inf)

    def _none_can_close(self, rows: np.ndarray, steps: np.ndarray) -> bool:
        """A bound, O(N) instead of O(A N): no open cycle can close while fewer peers have been heard at its cycle by
        any hosted UAV (`heard_max`) than it waits for (its live team peers, counted again when liveliness changed)."""
        h = self.h
        if self._counted_alive != h.alive_version:
            self._counted_alive = h.alive_version
            self.need_count[rows] = (self.needs[rows] & h.alive).sum(axis=1)
        heard = {s: int((h.book.heard_max >= s).sum()) for s in np.unique(steps).tolist()}
        return bool((np.array([heard[s] for s in steps.tolist()]) < self.need_count[rows]).all())

    def _warn_late(self, rows: list[int], steps: list[int], gaps: list[list[int]]) -> None:
        """One warning per cycle and set of missing peers, naming the hosted UAVs it holds for."""
        h = self.h
        by_gap: dict[tuple[int, tuple[int, ...]], list[int]] = {}
        for row, step, gap in zip(rows, steps, gaps):
            by_gap.setdefault((step, tuple(gap)), []).append(h.uavs[row].k)
        for (step, peers), uavs in by_gap.items():
            listed = list(peers[:MAX_LISTED]) + (["..."] if len(peers) > MAX_LISTED else [])
            h.log.warning("cycle %d: UAV%s %s heard no beacon from peers %s; computing the reward without them", step,
                          "s" if len(uavs) > 1 else "", uav_spec(uavs), listed)

    def _finish(self, rows: np.ndarray) -> None:
        if not len(rows):
            return
        h = self.h
        batch: Batch = [(int(i), self.open.pop(int(i))[0]) for i in rows]
        steps = np.array([m.step for _, m in batch])
        h.finish_cycle(batch, (h.book.heard[rows] == steps[:, None]) & ~h.own[rows])

    def close(self) -> None:
        """Close the open cycles with the beacons heard so far."""
        self._finish(np.array(sorted(self.open), dtype=np.int64))


class AgentAsyncClock:
    """Per hosted UAV, act on its newest sensor message only: it closes the previous cycle (align at the new
    location, reward from the beacons heard in the last few cycles) and starts the next one (move)."""

    def __init__(self, host: ClockedHost):
        self.h = host
        self.latest: dict[int, SensorStruct] = {}
        self.idle = True

    def on_sensors(self, row: int, msg: SensorStruct) -> None:
        self.latest[row] = msg

    def wait_s(self) -> float:
        return MAX_WAIT_S

    def awaits_sensors(self) -> int | None:
        """The last row: every tick the world sends each UAV its sensors, in UAV order."""
        return len(self.h.uavs) - 1

    def advance(self) -> None:
        h = self.h
        batch, self.latest = sorted(self.latest.items()), {}
        for i, msg in batch:
            h.sense(i, msg)
        batch = [(i, m) for i, m in batch if m.step > h.uavs[i].last_step]
        if not batch:
            return
        if h.decision_delay_s and h.stop.wait(h.decision_delay_s):
            return
        closing = [(i, m) for i, m in batch if h.uavs[i].moved_at is not None]
        if closing:
            h.decide_align(closing)
            rows = np.array([i for i, _ in closing])
            oldest = np.array([m.step for _, m in closing])[:, None] - ASYNC_BEACON_MAX_AGE
            heard = h.book.heard[rows]
            h.finish_cycle(closing, h.alive[None] & ~h.own[rows] & (heard >= 0) & (heard >= oldest))
        h.decide_move(batch)

    def close(self) -> None:
        """Nothing is open between sensor messages."""


AGENT_CLOCKS: dict[str, Callable[[ClockedHost], AgentClock]] = {"lockstep": AgentLockstepClock, "async": AgentAsyncClock}
