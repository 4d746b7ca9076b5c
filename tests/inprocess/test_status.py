"""The supervisor's status for a log (output not a terminal): short lines naming only what changed, the full table
every minute."""

from pathlib import Path

from common.messages import NodeStats
from prl.mission.status import PlainStatus
from prl.runtime.processes import Proc


def _stats(name: str, role: str, step: int, state: str = "train", reward: float = 1.0) -> NodeStats:
    return NodeStats(run="r", sender=name, step=step, seq=0, sim_time=0.0, wall_time=0.0, role=role, state=state,
                     msgs_in=10, msgs_out=10, dropped=0, link_lost=0, steps_per_s=4.0, reward=reward, sent={},
                     policy_errors=0, uavs=[])


def test_a_plain_status_line_is_short_names_only_the_processes_that_changed_and_the_full_table_comes_each_minute():
    procs = {name: Proc(name, ["true"], Path("/nonexistent")) for name in ("router", "world", "agent-1", "agent-2")}
    for p in procs.values():
        p.state = "running"
    stats = {"world": _stats("world", "world", 40), "agent-1": _stats("agent-1", "agent", 40),
             "agent-2": _stats("agent-2", "agent", 40, reward=2.0)}
    alive = {"world", "agent-1", "agent-2"}
    status = PlainStatus(full_every_s=60)
    first = status.update(0.0, "running", procs, stats, alive, uavs=[1, 2])
    assert "team: cycle 40, 4.0 cycles/s, mean reward 1.500, UAVs lost 0, late 0" in first[0]
    assert all(f"; {name} running" in first[0] for name in procs)          # everything is new at first
    assert len(first) == 1 + 4 + 1 and "  world running (train)" in first[2] and "step=40" in first[2]  # full table
    assert "msgs 30/30" in first[-1]

    stats = {**stats, "world": _stats("world", "world", 45)}
    quiet = status.update(5.0, "running", procs, stats, alive, uavs=[1, 2])
    assert len(quiet) == 1 and "; " not in quiet[0] and "team: cycle 45" in quiet[0] and len(quiet[0]) < 120

    procs["agent-2"].state, procs["agent-2"].restarts = "restarting", 1
    changed = status.update(10.0, "running", procs, stats, alive - {"agent-2"}, uavs=[1, 2])
    assert len(changed) == 1 and "; agent-2 restarting (train) pid=- restarts=1 alive=no" in changed[0]
    assert "agent-1" not in changed[0] and "UAVs lost 1" in changed[0]

    later = status.update(61.0, "running", procs, stats, alive - {"agent-2"}, uavs=[1, 2])
    assert len(later) == 1 + 4 + 1                                           # a minute on: the full table again
