"""The agent's two clocks, as strategies of one event loop (`AgentNode.run`).

The loop reads the inbox, stores peers' beacons itself and hands each sensor message to the clock
(`on_sensors`); then it lets the clock act (`advance`). The clock tells the loop how long it may block on the
inbox (`wait_s`) and whether a cycle is still open (`idle`); `close` ends an open cycle when the agent stops.
"""

from __future__ import annotations

import time
from collections import deque
from typing import TYPE_CHECKING

from common.messages import Sensors
from common.observation import MOVE

if TYPE_CHECKING:
    from agent.node import AgentNode

MAX_WAIT_S = 0.1                # the loop wakes at least this often (housekeeping, stop requests)
ASYNC_BEACON_MAX_AGE = 2        # cycles: an older peer beacon no longer counts towards M_n


class LockstepClock:
    """Move on the move-phase sensors; on the align-phase sensors align, then wait for this cycle's beacon from
    every live peer of the cycle's team (or `run.lockstep_timeout_s`) before the reward closes the cycle. Sensor
    messages that come while it waits are taken in order after."""

    def __init__(self, agent: AgentNode):
        self.a = agent
        self.queue: deque[Sensors] = deque()
        self.open: tuple[Sensors, set[int], float] | None = None    # align message, team, beacon deadline

    def on_sensors(self, msg: Sensors) -> None:
        self.queue.append(msg)

    @property
    def idle(self) -> bool:
        return self.open is None and not self.queue

    def wait_s(self) -> float:
        if self.open is None:
            return MAX_WAIT_S
        return min(max(self.open[2] - time.monotonic(), 0.0), MAX_WAIT_S)

    def advance(self) -> None:
        a = self.a
        while True:
            if self.open is not None:
                if not self._beacons_in():
                    return
                self.close()
            if not self.queue:
                return
            msg = self.queue.popleft()
            a.sense(msg)
            if msg.phase == MOVE:
                a.decide_move(msg)
                continue
            a.decide_align(msg)
            team = {k for k in range(1, a.n + 1) if msg.team[k - 1]}
            self.open = (msg, team, time.monotonic() + a.scenario.run.lockstep_timeout_s)

    def _beacons_in(self) -> bool:
        msg, team, deadline = self.open
        a = self.a
        missing = {k for k in a.peers_alive & team if k not in a.beacons or a.beacons[k].step < msg.step}
        if not missing:
            return True
        if time.monotonic() < deadline:
            return False
        a.log.warning("cycle %d: no beacon from peers %s; computing the reward without them", msg.step,
                      sorted(missing))
        return True

    def close(self) -> None:
        """Close the open cycle with the beacons heard so far."""
        if self.open is not None:
            msg = self.open[0]
            self.open = None
            self.a.finish_cycle(msg, [k for k, b in self.a.beacons.items() if b.step == msg.step])


class AsyncClock:
    """Act on the newest sensor message only: it closes the previous cycle (align at the new location, reward
    from the beacons heard in the last few cycles) and starts the next one (move)."""

    def __init__(self, agent: AgentNode):
        self.a = agent
        self.latest: Sensors | None = None
        self.idle = True

    def on_sensors(self, msg: Sensors) -> None:
        self.latest = msg

    def wait_s(self) -> float:
        return MAX_WAIT_S

    def advance(self) -> None:
        msg, self.latest = self.latest, None
        a = self.a
        if msg is None:
            return
        a.sense(msg)
        if msg.step <= a.last_step:
            return
        if a.decision_delay_s and a.stop.wait(a.decision_delay_s):
            return
        if a.moved_at is not None:
            a.decide_align(msg)
            a.finish_cycle(msg, [k for k, b in a.beacons.items()
                                 if k in a.peers_alive and b.step >= msg.step - ASYNC_BEACON_MAX_AGE])
        a.decide_move(msg)

    def close(self) -> None:
        """Nothing is open between sensor messages."""


CLOCKS = {"lockstep": LockstepClock, "async": AsyncClock}
