"""One deployment file across three "machines": network namespaces A, B and C on one Ethernet segment (a bridge in a
fourth namespace), each machine's part with its own router on its own address.

- Part by part: `prl up --deploy FILE --machine NAME` in each namespace; lockstep q-values equal the in-process
  runner, bit for bit; only A records; every summary names the deployment.
- One command: a Dask scheduler in A and a worker named after each machine in its namespace; `prl up --deploy FILE
  --scheduler ...` in A refuses a machine with no worker (exit 2, nothing started), then runs every part on its
  worker, prints each part's status, writes one summary and equals the runner; a SIGKILLed head leaves nothing
  running within 10 s.
- Losses: a part's `prl up` SIGKILLed and a worker SIGKILLed are each reported lost with their UAVs within a bound;
  Ctrl-C at the head then stops the rest; the mission ends incomplete (exit 3) and nothing is left within 10 s.

Needs root and `ip netns` (skipped otherwise). Only the namespaces' own addresses (10.213.9.0/24) are used, by every
router, the scheduler and the workers; the host's interfaces, routes and firewall are never touched. Processes are
ended by PID and the namespaces deleted even on failure.
"""

from __future__ import annotations

import json
import re
import signal
import sys
import time
from pathlib import Path

import psutil
import pytest

from tests.support.netns import Hosts, addr, make_hosts

STEPS, TEST_STEPS, SEED, RUN = 60, 10, 0, "netmission"
LAN = [("a", "10.213.9.1/24"), ("b", "10.213.9.2/24"), ("c", "10.213.9.3/24")]
ADDRESS = {m.upper(): addr(cidr) for m, cidr in LAN}
DASK = str(Path(sys.executable).parent / "dask")
LOCKSTEP = ["--clock", "lockstep", "--steps", str(STEPS), "--set", f"run.test_steps={TEST_STEPS}"]
ASYNC = ["--set", "run.clock=async", "--set", "run.time_scale=40", "--steps", "100000"]


@pytest.fixture
def machines(tmp_path):
    yield from make_hosts(tmp_path, ("a", "b", "c"), [], LAN)


def deployment_file(folder: Path, run: str = RUN) -> Path:
    path = folder / f"{run}.toml"
    path.write_text(f'run = "{run}"\n' + "".join(
        f'\n[machines.{m}]\nlisten = "tcp/{ip}:7447"\n' + ('runs = ["world", "recorder"]\n' if m == "A" else
                                                           f'uavs = "{"1,2" if m == "B" else "3"}"\n')
        for m, ip in ADDRESS.items()))
    return path


def reference_q() -> dict[str, list]:
    """UAV k's final motion q-values from the in-process runner."""
    from agent.labels import load_labels
    from common.config import load_scenario
    from prl.experiments.runner import RunBatch

    s = load_scenario("paper").replace(**{"run.clock": "lockstep", "run.train_steps": STEPS,
                                          "run.test_steps": TEST_STEPS, "run.seed": SEED})
    team = RunBatch(s, load_labels(s), [SEED], [s.learning.td_lambda])
    for _ in range(STEPS):
        team.cycle()
    return {str(k): team.agents.motion.q[k - 1].tolist() for k in (1, 2, 3)}


def wait_for(check, timeout_s: float, what: str) -> float:
    """Seconds until check() is true; AssertionError naming `what` after timeout_s."""
    start = time.monotonic()
    while not check():
        assert time.monotonic() - start < timeout_s, f"{what}: not within {timeout_s} s"
        time.sleep(0.1)
    return time.monotonic() - start


def dask_cluster(hosts: Hosts, workers: tuple[str, ...]) -> str:
    """A scheduler in A and a worker named after each of `workers` in its namespace, all on their namespace's
    address; returns the scheduler's address once they are registered."""
    info = hosts.folder / "scheduler.json"
    hosts.start("a", "scheduler", "scheduler", "--host", ADDRESS["A"], "--port", "0", "--dashboard-address",
                f"{ADDRESS['A']}:0", "--scheduler-file", str(info), argv=(DASK,))
    wait_for(lambda: info.is_file() and info.stat().st_size > 0, 30, "the scheduler's file")
    address = json.loads(info.read_text())["address"]
    for m in workers:
        add_worker(hosts, address, m)
    return address


def add_worker(hosts: Hosts, address: str, machine: str) -> None:
    hosts.start(machine.lower(), f"worker-{machine}", "worker", address, "--name", machine, "--nthreads", "1",
                "--host", ADDRESS[machine], "--dashboard-address", f"{ADDRESS[machine]}:0", "--no-nanny",
                argv=(DASK,))
    hosts.wait_for_log(f"worker-{machine}", "Registered to", 30)


def descendants(hosts: Hosts, names: tuple[str, ...]) -> list[psutil.Process]:
    """Every process the named processes of the test started, and theirs."""
    found = []
    for name, proc in hosts.procs:
        if name in names:
            found += psutil.Process(proc.pid).children(recursive=True)
    return found


def all_gone(procs: list[psutil.Process]) -> bool:
    return not any(p.is_running() and p.status() != psutil.STATUS_ZOMBIE for p in procs)


def test_part_by_part_across_three_namespaces_equals_the_runner(machines, tmp_path):
    deployment = deployment_file(tmp_path)
    parts = {m: machines.start(m.lower(), f"up-{m}", "up", "paper", *LOCKSTEP, "--deploy", str(deployment),
                               "--machine", m, "--out", str(tmp_path / m)) for m in ADDRESS}
    expected = reference_q()
    codes = {m: machines.wait(p, 180) for m, p in parts.items()}
    assert codes == {"A": 0, "B": 0, "C": 0}, "\n".join(machines.tail(f"up-{m}") for m in parts)
    summary = json.loads((tmp_path / "A" / "summary.json").read_text())
    assert {k: q["motion"] for k, q in summary["q"].items()} == expected
    assert summary["deployment"]["machine"] == "A" and set(summary["deployment"]["machines"]) == set(ADDRESS)
    for m, uavs in (("B", {"1", "2"}), ("C", {"3"})):
        assert set(json.loads((tmp_path / m / "summary.json").read_text())["q"]) == uavs
        assert not list((tmp_path / m).glob("*.mcap"))
    assert len(list((tmp_path / "A").glob("*.mcap"))) == 1


def test_one_command_runs_each_part_on_its_machines_worker_and_a_killed_head_leaves_nothing(machines, tmp_path):
    deployment = deployment_file(tmp_path)
    scheduler = dask_cluster(machines, ("A", "B"))
    refused = machines.start("a", "refused", "up", "paper", "--deploy", str(deployment), "--scheduler", scheduler,
                             "--out", str(tmp_path / "refused"))
    assert machines.wait(refused, 60) == 2 and "no Dask worker named C" in machines.log("refused")
    assert not (tmp_path / "refused").exists()
    add_worker(machines, scheduler, "C")

    head = machines.start("a", "head", "up", "paper", *LOCKSTEP, "--deploy", str(deployment), "--scheduler", scheduler,
                          "--out", str(tmp_path / "out"))
    expected = reference_q()
    assert machines.wait(head, 240) == 0, machines.tail("head")
    summary = json.loads((tmp_path / "out" / "deployment-summary.json").read_text())
    assert summary["exit"] == 0 and summary["lost"] == [] and set(summary["parts"]) == set(ADDRESS)
    assert {k: q["motion"] for k, q in summary["parts"]["A"]["summary"]["q"].items()} == expected
    assert "prl up: A: " in machines.log("head"), machines.tail("head")       # the parts' status, every 5 s

    head = machines.start("a", "head-killed", "up", "paper", *ASYNC, "--deploy", str(deployment_file(tmp_path, "killed")),
                          "--scheduler", scheduler, "--out", str(tmp_path / "killed"))
    wait_for(lambda: running(tmp_path / "killed"), 90, "the killed head's mission running")
    started = descendants(machines, ("worker-A", "worker-B", "worker-C"))
    assert len(started) >= 6, started            # each part's prl up and its router, world, agents, recorder
    head.send_signal(signal.SIGKILL)
    gone = wait_for(lambda: all_gone(started), 10, "every process of the parts after the head's SIGKILL")
    print(f"\nDEPLOY SIGKILLed head: nothing of the parts left after {gone:.1f} s")


def test_a_part_killed_and_a_worker_killed_are_reported_lost_and_ctrl_c_ends_the_rest(machines, tmp_path):
    deployment = deployment_file(tmp_path)
    scheduler = dask_cluster(machines, ("A", "B", "C"))
    out = tmp_path / "out"
    head = machines.start("a", "head", "up", "paper", *ASYNC, "--deploy", str(deployment), "--scheduler", scheduler,
                          "--out", str(out))
    wait_for(lambda: running(out), 90, "the mission running")
    started = descendants(machines, ("worker-A", "worker-B", "worker-C"))
    part_c = next(p for p in descendants(machines, ("worker-C",)) if "--machine" in p.cmdline())
    part_c.send_signal(signal.SIGKILL)
    after = wait_for(lambda: "machine C lost after" in machines.log("head"), 10, "the killed part reported lost")
    worker_b = next(p for n, p in machines.procs if n == "worker-B")
    worker_b.kill()
    after_worker = wait_for(lambda: "machine B lost after" in machines.log("head"), 15, "the killed worker reported")
    head.send_signal(signal.SIGINT)
    assert machines.wait(head, 90) == 3, machines.tail("head")
    gone = wait_for(lambda: all_gone(started), 10, "every process of the parts after Ctrl-C")
    summary = json.loads((out / "deployment-summary.json").read_text())
    assert summary["exit"] == 3 and set(summary["lost"]) == {"B", "C"}
    assert summary["parts"]["C"]["uavs"] == "3" and "SIGKILL" in summary["parts"]["C"]["lost"]
    assert summary["parts"]["B"]["uavs"] == "1-2" and "left the cluster" in summary["parts"]["B"]["lost"]
    assert summary["parts"]["A"]["exit"] is not None
    print(f"\nDEPLOY part SIGKILLed: reported after {after:.1f} s; worker SIGKILLed: {after_worker:.1f} s; "
          f"nothing left {gone:.1f} s after Ctrl-C")


def running(out: Path) -> bool:
    """The world machine's part reports the team past its tenth cycle with no UAV lost."""
    log = out / "A" / "prl-up.log"
    text = log.read_text(errors="replace") if log.is_file() else ""
    return re.search(r"team: cycle [1-9][0-9]+,.* UAVs lost 0", text) is not None
