"""The supervisor's status view: one row per process (its state, the node's own state from its stats, pid,
restarts, liveliness, cycle, rate, reward, messages, drops; an agent host's row sums its UAVs), then a team line
(the world's cycle and rate, the mean reward, all messages and drops, UAVs lost or late), as a rich table or, for a
log, as short lines that name only what changed."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from datetime import datetime

from rich.table import Table

from common.messages import NodeStats
from prl.runtime.processes import Proc

HEADER = ["process", "state", "node state", "pid", "restarts", "alive", "step", "steps/s", "reward", "msgs in/out",
          "dropped", "policy"]
LATE_CYCLES = 2          # a UAV this many cycles behind the world counts as late
FULL_TABLE_EVERY_S = 60.0


@dataclass
class Members:
    """Which nodes' stats a process's row covers: its own name, or an agent host's UAVs (agent-K each); and the
    policy an agent process's UAVs fly."""

    of: dict[str, list[str]]
    policy: dict[str, str] = field(default_factory=dict)

    def __call__(self, name: str) -> list[str]:
        return self.of.get(name, [name])


def _dropped(dropped: int, lost: int) -> str:
    return f"{dropped}" + (f" +{lost} link" if lost else "")


def _row(name: str, proc: Proc, nodes: list[str], stats: dict[str, NodeStats], alive: set[str], policy: str
         ) -> list[str]:
    got = [stats[n] for n in nodes if n in stats]
    up = sum(n in alive for n in nodes)
    seen = "-" if name == "router" else ("yes" if up == len(nodes) else "no" if not up else f"{up}/{len(nodes)}")
    if not got:
        return [name, proc.state, "-", str(proc.pid or "-"), str(proc.restarts), seen, "-", "-", "-", "-", "-", policy]
    state = Counter(s.state for s in got).most_common(1)[0][0]
    errors = sum(s.policy_errors for s in got)
    return [name, proc.state, state, str(proc.pid or "-"), str(proc.restarts), seen,
            str(min(s.step for s in got)), f"{min(s.steps_per_s for s in got):.0f}",
            f"{sum(s.reward for s in got) / len(got):.3f}",
            f"{sum(s.msgs_in for s in got)}/{sum(s.msgs_out for s in got)}",
            _dropped(sum(s.dropped for s in got), sum(s.link_lost for s in got)),
            policy + (f" ({errors} errors)" if errors else "")]


def rows(procs: dict[str, Proc], stats: dict[str, NodeStats], alive: set[str],
         members: Members | None = None) -> list[list[str]]:
    members = members or Members({})
    return [_row(name, proc, members(name), stats, alive, members.policy.get(name, "-")) for name, proc in procs.items()]


def _team(stats: dict[str, NodeStats], alive: set[str], uavs: list[int]) -> tuple[str, list[int], list[int]]:
    """The start of a team line (the world's cycle and rate, the UAVs' mean reward) and the UAVs lost (no
    liveliness) and late (behind the world)."""
    world = stats.get("world")
    agents = [stats[f"agent-{k}"] for k in uavs if f"agent-{k}" in stats]
    lost = [k for k in uavs if f"agent-{k}" not in alive]
    late = [k for k in uavs if world is not None and f"agent-{k}" in stats
            and stats[f"agent-{k}"].step < world.step - LATE_CYCLES]
    reward = f"{sum(s.reward for s in agents) / len(agents):.3f}" if agents else "-"
    head = (f"team: cycle {world.step if world else '-'}, {world.steps_per_s if world else 0:.1f} cycles/s, "
            f"mean reward {reward}")
    return head, lost, late


def team_line(stats: dict[str, NodeStats], alive: set[str], uavs: list[int]) -> str:
    """The whole team at a glance: the world's cycle and rate, the UAVs' mean reward, all messages and drops, and
    which UAVs are lost or late."""
    head, lost, late = _team(stats, alive, uavs)
    every = list(stats.values())
    return (f"{head}, msgs {sum(s.msgs_in for s in every)}/{sum(s.msgs_out for s in every)}, "
            f"dropped {sum(s.dropped for s in every)}, UAVs lost {_listed(lost)}, late {_listed(late)}")


def _listed(ids: list[int], most: int = 8) -> str:
    if not ids:
        return "0"
    shown = ",".join(map(str, ids[:most])) + (",..." if len(ids) > most else "")
    return f"{len(ids)} ({shown})"


def table(title: str, procs: dict[str, Proc], stats: dict[str, NodeStats], alive: set[str],
          members: Members | None = None, uavs: list[int] | None = None) -> Table:
    t = Table(title=title, caption=team_line(stats, alive, uavs) if uavs else None)
    for h in HEADER:
        t.add_column(h, justify="right" if h not in ("process", "state", "node state") else "left")
    for row in rows(procs, stats, alive, members):
        t.add_row(*row)
    return t


def _process_text(r: list[str], full: bool) -> str:
    text = f"{r[0]} {r[1]} ({r[2]}) pid={r[3]} restarts={r[4]} alive={r[5]}"
    return text + (f" step={r[6]} rate={r[7]}/s reward={r[8]} msgs={r[9]} dropped={r[10]} policy={r[11]}"
                   if full else "")


def short_team_line(stats: dict[str, NodeStats], alive: set[str], uavs: list[int]) -> str:
    """The team's cycle, rate and mean reward, and how many UAVs are lost or late."""
    head, lost, late = _team(stats, alive, uavs)
    return f"{head}, UAVs lost {len(lost)}, late {len(late)}"


class PlainStatus:
    """The status for a log, when the output is not a terminal: each `update` one short line (the team's cycle, rate
    and reward, then only the processes whose state, restarts or liveliness changed since the line before), and
    every `full_every_s` the whole table, one line per process, then the full team line."""

    def __init__(self, full_every_s: float = FULL_TABLE_EVERY_S):
        self.full_every_s = full_every_s
        self.shown: dict[str, tuple[str, ...]] = {}
        self.last_full: float | None = None

    def update(self, now: float, mission_state: str, procs: dict[str, Proc], stats: dict[str, NodeStats],
               alive: set[str], members: Members | None = None, uavs: list[int] | None = None) -> list[str]:
        """The lines to print now (`now`: time.monotonic())."""
        stamp = f"[{datetime.now().strftime('%H:%M:%S')}] mission {mission_state}"
        table = rows(procs, stats, alive, members)
        changed = [r for r in table if self.shown.get(r[0]) != (r[1], r[2], r[4], r[5])]
        self.shown = {r[0]: (r[1], r[2], r[4], r[5]) for r in table}
        team = short_team_line(stats, alive, uavs) if uavs else f"{len(procs)} processes"
        lines = [f"{stamp}: {team}" + "".join(f"; {_process_text(r, False)}" for r in changed)]
        if self.last_full is None or now - self.last_full >= self.full_every_s:
            self.last_full = now
            lines += [f"  {_process_text(r, True)}" for r in table]
            lines += [f"  {team_line(stats, alive, uavs)}"] if uavs else []
        return lines
