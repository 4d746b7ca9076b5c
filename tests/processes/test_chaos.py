"""Random faults in one mission: a lockstep `team10` mission in two agent hosts, SIGKILLed at seeded cycles (the
world twice, a host twice, the recorder and the router once each). It must end with the documented exit status
(3: it ran to its end, incomplete), name every UAV and what it lost in its summary, count the recording's loss
exactly over every file (the killed recorder's recovered), and leave no process behind."""

from __future__ import annotations

import json
import os
import random
import signal
import time
from pathlib import Path

from common.errors import ExitCode
from tests.support.cluster import reap, start_up, world_cycle

SEED = 20
STEPS = 900
VICTIMS = ("world", "world", "host", "host", "recorder", "router")
HOSTS = ("host-1-5", "host-6-10")
ROLES = {"world": "world", "agent": "host", "record": "recorder", "router": "router"}


def children(parent: int) -> dict[int, str]:
    """The mission's processes now (the supervisor's children) by PID, each named by its role."""
    found = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            argv = (stat.parent / "cmdline").read_bytes().split(b"\0")
        except (OSError, IndexError):
            continue
        if int(fields[1]) != parent or b"prl.cli" not in argv:
            continue
        role = ROLES.get(argv[argv.index(b"prl.cli") + 1].decode(), "?")
        if role == "host":
            role = "host-" + argv[argv.index(b"--uav") + 1].decode()
        found[int(stat.parent.name)] = role
    return found


def victim_at(proc, err: Path, ckpt: Path, cycle: int, victim: str, seen: dict[int, str]) -> int:
    """The PID of `victim` once the world's checkpoint has passed `cycle` with it running (the mission's
    processes seen on the way are added to `seen`)."""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        now = children(proc.pid)
        seen.update(now)
        pids = [pid for pid, role in now.items() if role == victim]
        if pids and world_cycle(ckpt) >= cycle:
            return pids[0]
        time.sleep(0.05)
    raise AssertionError(f"cycle {cycle} with {victim} running not reached (up exit {proc.poll()}):\n"
                         f"{err.read_text()[-4000:]}")


def running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_a_team_in_hosts_survives_random_kills_and_says_what_it_lost(tmp_path):
    rng = random.Random(SEED)
    schedule = sorted(rng.sample(range(150, STEPS - 400, 10), len(VICTIMS)))
    victims = [HOSTS[rng.randrange(2)] if v == "host" else v for v in rng.sample(VICTIMS, len(VICTIMS))]
    proc, err = start_up(tmp_path, "team10", "--clock", "lockstep", "--steps", str(STEPS), "--agents-per-process",
                         "5", "--set", "run.test_steps=20", "--set", "run.checkpoint_every=10", "--run", "chaos")
    ckpt = tmp_path / "out" / "checkpoints" / "world.ckpt.json"
    seen: dict[int, str] = {}
    started = time.monotonic()
    try:
        for cycle, victim in zip(schedule, victims):
            pid = victim_at(proc, err, ckpt, cycle, victim, seen)
            os.kill(pid, signal.SIGKILL)
            print(f"CHAOS cycle {world_cycle(ckpt)}: SIGKILL {victim} (pid {pid})")
        while proc.poll() is None and time.monotonic() - started < 140:     # about 60 s here
            seen.update(children(proc.pid))
            time.sleep(0.2)
        code = proc.wait(10)
    finally:
        reap(proc)
    elapsed = time.monotonic() - started
    log = err.read_text()
    assert code == ExitCode.INCOMPLETE, log[-4000:]
    for victim in set(victims):                        # each victim was restarted, and nothing failed for good
        assert f"restarting {victim}" in log, log[-4000:]
    assert "failed permanently" not in log
    assert not [pid for pid in seen if running(pid)], seen          # no process left behind
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["train_steps"] == STEPS and summary["complete"] is False
    assert sorted(summary["uavs"], key=int) == [str(k) for k in range(1, 11)]
    assert sorted(summary["q"], key=int) == [str(k) for k in range(1, 11)]
    for k, row in summary["uavs"].items():             # the router's death lost every UAV for a while
        assert row["lost"] and all(loss["to_cycle"] is not None for loss in row["lost"]), (k, row)
    recording = summary["recording"]
    assert recording["counted"] and recording["missing"], recording   # the recorder's and router's deaths lost some
    files = sorted((tmp_path / "out").glob("chaos-*.mcap"))
    damaged = [f for f in files if not f.name.endswith(".recovered.mcap")
               and not f.with_name(f.stem + ".recovered.mcap").exists()]
    from prl.recording.reading import read_mcap
    assert all(read_mcap(f).complete for f in damaged), files       # each file complete, or recovered beside it
    assert len([f for f in files if not f.name.endswith(".recovered.mcap")]) == 2, files
    print(f"CHAOS done in {elapsed:.0f} s: exit {code}; lost per UAV "
          f"{ {k: len(row['lost']) for k, row in summary['uavs'].items()} }; recording missing "
          f"{sum(recording['missing'].values())} messages on {len(recording['missing'])} channels")
