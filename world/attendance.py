"""Who was there: per UAV, the cycles it decided and when and for how long it was lost, as the world saw it.

A UAV decided a cycle when the world got its commands for it in time: both phases' in lockstep, a move command
in async. It is lost from the moment its liveliness token goes (or from the start, if it never came) until the
token is back. A mission is complete when the world ran every cycle and no UAV was lost; in lockstep also every
UAV decided every cycle (async agents decide at their own pace, so a missed tick there is not a loss).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np


class Attendance:
    """Per UAV 1..n: cycles decided, and loss episodes (first cycle lost, first cycle back, wall seconds)."""

    def __init__(self, n: int):
        self.n = n
        self.decided = np.zeros(n + 1, dtype=np.int64)        # index 0 unused
        self.cycles = 0                                        # cycles run
        self.episodes: dict[int, list[dict[str, Any]]] = {k: [] for k in range(1, n + 1)}
        self._lost_since: dict[int, float] = {}                # UAV -> monotonic time it was lost

    def lost(self, k: int, cycle: int, mid_mission: bool = True) -> None:
        """UAV k is lost from `cycle` (`mid_mission` False: it never came at the start)."""
        if k in self._lost_since:
            return
        self._lost_since[k] = time.monotonic() if mid_mission else -np.inf
        self.episodes[k].append({"from_cycle": cycle, "to_cycle": None, "seconds": None})

    def back(self, k: int, cycle: int) -> None:
        since = self._lost_since.pop(k, None)
        if since is None:
            return
        episode = self.episodes[k][-1]
        episode["to_cycle"] = cycle
        episode["seconds"] = round(time.monotonic() - since, 3) if np.isfinite(since) else None

    def lost_within(self, seconds: float) -> list[int]:
        """The UAVs lost mid-mission less than `seconds` ago and not back yet."""
        now = time.monotonic()
        return sorted(k for k, since in self._lost_since.items() if now - since < seconds)

    def cycle_done(self, decided: list[int]) -> None:
        """One cycle ran; `decided` are the UAVs whose commands for it came in time (lockstep)."""
        self.cycles += 1
        self.decided[decided] += 1

    def decided_one(self, k: int) -> None:
        """UAV k decided one more cycle (async: a move command for a cycle it had not decided yet)."""
        self.decided[k] += 1

    def complete(self, lockstep: bool) -> bool:
        """Nobody lost, and in lockstep every UAV decided every cycle it ran."""
        lost = any(self.episodes.values())
        return not lost and (not lockstep or bool(np.all(self.decided[1:] == self.cycles)))

    def report(self) -> dict[str, dict[str, Any]]:
        """Per UAV id (as a string): cycles decided of cycles run, and its loss episodes (an open one has
        `to_cycle` None and `seconds` up to now)."""
        now = time.monotonic()
        out = {}
        for k in range(1, self.n + 1):
            episodes = [dict(e) for e in self.episodes[k]]
            if k in self._lost_since and np.isfinite(self._lost_since[k]):
                episodes[-1]["seconds"] = round(now - self._lost_since[k], 3)
            out[str(k)] = {"decided": int(self.decided[k]), "of": self.cycles, "lost": episodes}
        return out

    def summary_line(self) -> str:
        return describe(self.report())

    def state(self) -> dict[str, Any]:
        """What a world checkpoint keeps, so a restarted world still knows earlier losses."""
        return {"decided": self.decided.tolist(), "cycles": self.cycles, "episodes": self.report()}

    def restore(self, data: dict[str, Any]) -> None:
        self.decided[:] = data["decided"]
        self.cycles = int(data["cycles"])
        for k, row in data["episodes"].items():
            # an episode still open when the world went down stays open; its seconds count on from the restart
            self.episodes[int(k)] = [dict(e) for e in row["lost"]]
            if row["lost"] and row["lost"][-1]["to_cycle"] is None:
                self._lost_since[int(k)] = time.monotonic() - float(row["lost"][-1]["seconds"] or 0.0)


def describe(report: dict[str, dict[str, Any]]) -> str:
    """Who missed what in an attendance report, in one line: e.g. "UAV 2 decided 390 of 800 cycles, lost 1 time
    (6.1 s) from cycle 300"."""
    parts = []
    for k, row in report.items():
        if row["decided"] == row["of"] and not row["lost"]:
            continue
        text = f"UAV {k} decided {row['decided']} of {row['of']} cycles"
        if row["lost"]:
            seconds = sum(e["seconds"] or 0.0 for e in row["lost"])
            never_back = " (never back)" if row["lost"][-1]["to_cycle"] is None else ""
            text += (f", lost {len(row['lost'])}x for {seconds:.1f} s from cycle {row['lost'][0]['from_cycle']}"
                     f"{never_back}")
        parts.append(text)
    return "; ".join(parts) or "every UAV decided every cycle"
