"""The supervisor's status view: one row per process (its state, the node's own state from its stats, pid,
restarts, liveliness, cycle, rate, reward, messages, drops), as a rich table or as plain lines."""

from __future__ import annotations

import sys
from datetime import datetime

from rich.table import Table

from common.messages import NodeStats
from prl.procs import Proc

HEADER = ["process", "state", "node state", "pid", "restarts", "alive", "step", "steps/s", "reward", "msgs in/out",
          "dropped"]


def rows(procs: dict[str, Proc], stats: dict[str, NodeStats], alive: set[str]) -> list[list[str]]:
    out = []
    for name, proc in procs.items():
        st = stats.get(name)
        seen = "yes" if name in alive else ("-" if name == "router" else "no")
        out.append([name, proc.state, st.state if st else "-", str(proc.pid or "-"), str(proc.restarts), seen,
                    str(st.step) if st else "-", f"{st.steps_per_s:.0f}" if st else "-",
                    f"{st.reward:.3f}" if st else "-", f"{st.msgs_in}/{st.msgs_out}" if st else "-",
                    (f"{st.dropped}" + (f" +{st.link_lost} link" if st.link_lost else "")) if st else "-"])
    return out


def table(title: str, procs: dict[str, Proc], stats: dict[str, NodeStats], alive: set[str]) -> Table:
    t = Table(title=title)
    for h in HEADER:
        t.add_column(h, justify="right" if h not in ("process", "state", "node state") else "left")
    for row in rows(procs, stats, alive):
        t.add_row(*row)
    return t


def plain_line(mission_state: str, procs: dict[str, Proc], stats: dict[str, NodeStats], alive: set[str]) -> None:
    """One status line on stderr (when the output is not a terminal)."""
    parts = [f"{r[0]} {r[1]} ({r[2]}) pid={r[3]} restarts={r[4]} step={r[6]} rate={r[7]}/s reward={r[8]} "
             f"msgs={r[9]} dropped={r[10]}" for r in rows(procs, stats, alive)]
    print(f"[{datetime.now().strftime('%H:%M:%S')}] mission {mission_state}: " + "; ".join(parts),
          file=sys.stderr, flush=True)
