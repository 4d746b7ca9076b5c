"""The world's two clocks, as strategies of one event loop (`WorldNode.run_cycle`).

A clock starts a cycle (`begin`), takes the commands the loop reads from the inbox (`on_command`), tells the loop
how long it may block on the inbox (`wait_s`) and says when the cycle is over (`finished`, which also advances
the cycle's phases). `WorldLockstepClock` waits for every live agent's command in each phase; `WorldAsyncClock` ticks
every step_s / time_scale wall seconds and applies the latest command of each UAV.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from common.config import Scenario
from common.observation import ALIGN, MOVE
from world.attendance import Attendance
from world.dynamics import World

MAX_WAIT_S = 0.1                # the loop wakes at least this often (housekeeping, stop requests)
LATENCY_WINDOW = 50             # cycles a sensor publish time is kept to match commands against
MAX_LATENCY_SAMPLES = 100_000
CommandStruct = Any
"""One UAV's checked Command as the world receives it: a row of a CommandBundle (fields as lists, `step` set)."""


class ClockedWorld(Protocol):
    """What a clock uses of the world node it drives: the model, who is alive, the aims it applies, attendance,
    and the two publications of a cycle (`publish_sensors`, `publish_state`)."""

    scenario: Scenario
    stop: threading.Event
    log: logging.Logger
    world: World
    n: int                          # the team's size
    step: int                       # the cycle running
    first_step: int                 # the mission's first cycle here (a resumed world's is later than 0)
    mission_start: float            # time.monotonic() when the mission's first cycle began
    live: set[int]                  # the agents alive, by UAV id
    live_version: int               # counts liveliness changes
    aims: np.ndarray                # (n,) the target each camera aims at, -1 for none
    attendance: Attendance

    def publish_sensors(self, t: int, phase: str, team: set[int]) -> None: ...

    def publish_state(self, t: int) -> None: ...


class WorldClock(Protocol):
    """What the world node's loop uses of its clock."""

    def begin(self, t: int) -> None: ...

    def on_command(self, k: int, step: int, cmd: CommandStruct) -> None: ...

    def wait_s(self) -> float: ...

    def finished(self) -> bool: ...

    def result(self) -> dict[str, Any]: ...


class WorldLockstepClock:
    """Each phase waits for the command of every agent alive at the cycle's start and still alive; silent ones
    are held still (move) or aim at nothing (align) after `run.lockstep_timeout_s`. Deterministic: equal to the
    in-process runner. A stop request does not cut a cycle short, so a stopped mission ends at a cycle boundary."""

    def __init__(self, world: ClockedWorld):
        self.w = world
        self.times = PhaseTimes()
        self.t = 0
        self.phase = MOVE
        self.expected: set[int] = set()
        self.got: dict[int, CommandStruct] = {}
        self.moved: list[int] = []          # the UAVs whose move command of this cycle came in time
        self.deadline = 0.0
        self.waiting: set[int] | None = None
        self.live_seen = -1

    def begin(self, t: int) -> None:
        w = self.w
        self.t = t
        self.times.start()
        w.world.begin_cycle()
        self.expected = set(w.live)
        w.publish_sensors(t, MOVE, self.expected)
        self.times.lap("sense_move")
        self._await(MOVE)

    def _await(self, phase: str) -> None:
        self.phase, self.got = phase, {}
        self.waiting = None         # the live agents of the phase not heard yet (made lazily)
        self.deadline = time.monotonic() + self.w.scenario.run.lockstep_timeout_s

    def on_command(self, k: int, step: int, cmd: CommandStruct) -> None:
        if step == self.t and cmd.phase == self.phase:
            self.got[k] = cmd
            if self.waiting is not None:
                self.waiting.discard(k)

    def wait_s(self) -> float:
        return min(max(self.deadline - time.monotonic(), 0.0), MAX_WAIT_S)

    def finished(self) -> bool:
        while self._phase_complete():
            if self.phase == ALIGN:
                self.times.lap("wait_align")
                self.w.attendance.cycle_done([k for k in self.moved if k in self.got])
                self.w.aims[:] = [self.got[k].aim if k in self.got else -1 for k in range(1, self.w.n + 1)]
                self.w.publish_state(self.t)
                self.times.lap("ground_truth")
                return True
            self.times.lap("wait_move")
            self.moved = sorted(self.got)
            self._move()
            self.w.publish_sensors(self.t, ALIGN, self.expected)
            self.times.lap("fly_sense_align")
            self._await(ALIGN)
        return False

    def _phase_complete(self) -> bool:
        if self.waiting is None or self.live_seen != self.w.live_version:   # made again when liveliness changed
            self.live_seen = self.w.live_version
            self.waiting = (self.expected & self.w.live) - set(self.got)
        waiting = self.waiting
        if not waiting:
            return True
        if time.monotonic() < self.deadline:
            return False
        self.w.log.warning("cycle %d %s: no command from agents %s after %.1f s; holding them still", self.t,
                           self.phase, sorted(waiting), self.w.scenario.run.lockstep_timeout_s)
        return True

    def _move(self) -> None:
        n, pos = self.w.n, self.w.world.state.uav_pos[0]
        destinations = np.array([self.got[k].destination if k in self.got else pos[k - 1] for k in range(1, n + 1)])
        active = np.array([k in self.got for k in range(1, n + 1)])
        self.w.world.move(destinations[None], active[None])

    def result(self) -> dict[str, Any]:
        return {"lockstep_phase_us": self.times.means_us()} if self.times.cycles else {}


class WorldAsyncClock:
    """One tick per step_s / time_scale wall seconds: sense, take commands for the tick's duration, apply the
    latest ones. Commands decided before a re-placement of the world are stale and ignored. A stop request ends
    the tick at once."""

    def __init__(self, world: ClockedWorld):
        self.w = world
        self.period = world.scenario.world.step_s / world.scenario.run.time_scale
        self.next_tick: float | None = None
        self.epoch = 0
        self.latest_dest: dict[int, np.ndarray] = {}
        self.decisions: dict[int, int] = {}        # move commands received per UAV
        self.last_decided: dict[int, int] = {}     # per UAV: the newest cycle it sent a move command for
        self.latencies_s: list[float] = []         # sensor publish -> matching command arrival
        self.sent_at: dict[int, float] = {}

    def begin(self, t: int) -> None:
        w = self.w
        if self.next_tick is None:
            self.next_tick = time.monotonic()
        if w.world.begin_cycle() or t in (w.first_step, w.scenario.run.train_steps):
            self.epoch, self.latest_dest = t, {}
            w.aims[:] = -1
        w.publish_sensors(t, MOVE, w.live)
        self.sent_at[t] = time.monotonic()
        self.sent_at.pop(t - LATENCY_WINDOW, None)
        self.next_tick += self.period

    def on_command(self, k: int, step: int, cmd: CommandStruct) -> None:
        if step < self.epoch:
            return
        if cmd.phase == MOVE:
            self.latest_dest[k] = cmd.destination
            self.decisions[k] = self.decisions.get(k, 0) + 1
            if step > self.last_decided.get(k, -1):
                self.last_decided[k] = step
                self.w.attendance.decided_one(k)
            sent = self.sent_at.get(step)
            if sent is not None and len(self.latencies_s) < MAX_LATENCY_SAMPLES:
                self.latencies_s.append(time.monotonic() - sent)
        elif cmd.aim >= 0:
            self.w.aims[k - 1] = cmd.aim

    def wait_s(self) -> float:
        assert self.next_tick is not None        # begin sets it
        return min(max(self.next_tick - time.monotonic(), 0.0), MAX_WAIT_S)

    def finished(self) -> bool:
        w = self.w
        assert self.next_tick is not None        # begin sets it
        if time.monotonic() < self.next_tick and not w.stop.is_set():
            return False
        pos = w.world.state.uav_pos[0]
        w.world.move(np.array([self.latest_dest.get(k, pos[k - 1]) for k in range(1, w.n + 1)])[None])
        w.attendance.cycle_done([])
        w.publish_state(w.step)
        if self.next_tick < time.monotonic() - self.period:
            self.next_tick = time.monotonic()  # fell behind: do not try to catch up in a burst
        return True

    def result(self) -> dict[str, Any]:
        if not self.latencies_s:
            return {}
        wall = time.monotonic() - self.w.mission_start
        return {"async_latency_p50_ms": 1e3 * float(np.percentile(self.latencies_s, 50)),
                "async_latency_p99_ms": 1e3 * float(np.percentile(self.latencies_s, 99)),
                "async_decisions_per_s": {str(k): n / wall for k, n in sorted(self.decisions.items())}}


class PhaseTimes:
    """Wall time spent in each part of a lockstep cycle, summed over cycles: where the cycle time goes."""

    def __init__(self) -> None:
        self.sums: dict[str, float] = {}
        self.cycles = 0
        self._last = 0.0

    def start(self) -> None:
        self.cycles += 1
        self._last = time.perf_counter()

    def lap(self, part: str) -> None:
        """Charge the time since the start or the previous lap to `part`."""
        now = time.perf_counter()
        self.sums[part] = self.sums.get(part, 0.0) + now - self._last
        self._last = now

    def means_us(self) -> dict[str, float]:
        return {part: 1e6 * total / self.cycles for part, total in self.sums.items()}


WORLD_CLOCKS: dict[str, Callable[[ClockedWorld], WorldClock]] = {"lockstep": WorldLockstepClock, "async": WorldAsyncClock}
