"""The deployment's wall-time goal, measured: one team300 lockstep mission across three network namespaces (A: world
and recorder; B: UAVs 1-150; C: UAVs 151-300), run by the three hand-written `prl up` commands and by one
`prl up --deploy FILE --scheduler ...` through a Dask worker in each namespace, alternately, `--pairs` times.

    sudo .venv/bin/python -m tests.support.deploy_wall --steps 150 --pairs 2

Needs root and `ip netns`; uses only the namespaces' own addresses (tests/support/netns.py). Prints each run's wall
time and the ratio of the medians.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

from tests.support.netns import Hosts, addr

LAN = [("a", "10.213.9.1/24"), ("b", "10.213.9.2/24"), ("c", "10.213.9.3/24")]
IP = {short.upper(): addr(cidr) for short, cidr in LAN}
DASK = str(Path(sys.executable).parent / "dask")


def by_hand(hosts: Hosts, folder: Path, run: str, mission: list[str]) -> float:
    a = f"tcp/{IP['A']}:7447"
    commands = {"A": ["--listen", a, "--no-agents"],
                "B": ["--agents", "1-150", "--no-world", "--listen", f"tcp/{IP['B']}:7447", "--link", a],
                "C": ["--agents", "151-300", "--no-world", "--listen", f"tcp/{IP['C']}:7447", "--link", a]}
    start = time.monotonic()
    procs = [hosts.start(m.lower(), f"{run}-{m}", "up", "team300", "--run", run, *mission, *args, "--out",
                         str(folder / run / m)) for m, args in commands.items()]
    codes = [hosts.wait(p, 900) for p in procs]
    assert codes == [0, 0, 0], codes
    return time.monotonic() - start


def by_deployment(hosts: Hosts, folder: Path, run: str, mission: list[str], scheduler: str) -> float:
    deployment = folder / f"{run}.toml"
    deployment.write_text(f'run = "{run}"\n[machines.A]\nlisten = "tcp/{IP["A"]}:7447"\nruns = ["world", "recorder"]\n'
                          f'[machines.B]\nlisten = "tcp/{IP["B"]}:7447"\nuavs = "1-150"\n'
                          f'[machines.C]\nlisten = "tcp/{IP["C"]}:7447"\nuavs = "151-300"\n')
    start = time.monotonic()
    head = hosts.start("a", f"{run}-head", "up", "team300", *mission, "--deploy", str(deployment), "--scheduler",
                       scheduler, "--out", str(folder / run))
    assert hosts.wait(head, 900) == 0, hosts.tail(f"{run}-head")
    return time.monotonic() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=150)
    parser.add_argument("--pairs", type=int, default=2)
    args = parser.parse_args()
    mission = ["--clock", "lockstep", "--steps", str(args.steps), "--set", "run.test_steps=0"]
    folder = Path(tempfile.mkdtemp(prefix="deploy-wall-"))
    hosts = Hosts(folder)
    try:
        for short in ("a", "b", "c"):
            assert not hosts.add_netns(short), short
        assert not hosts.lan(LAN)
        info = folder / "scheduler.json"
        hosts.start("a", "scheduler", "scheduler", "--host", IP["A"], "--port", "0", "--dashboard-address",
                    f"{IP['A']}:0", "--scheduler-file", str(info), argv=(DASK,))
        deadline = time.monotonic() + 30
        while not (info.is_file() and info.stat().st_size):
            assert time.monotonic() < deadline, f"the scheduler wrote no {info} in 30 s:\n{hosts.tail('scheduler')}"
            time.sleep(0.1)
        scheduler = json.loads(info.read_text())["address"]
        for m in IP:
            hosts.start(m.lower(), f"worker-{m}", "worker", scheduler, "--name", m, "--nthreads", "1", "--host", IP[m],
                        "--dashboard-address", f"{IP[m]}:0", "--no-nanny", argv=(DASK,))
            hosts.wait_for_log(f"worker-{m}", "Registered to", 30)
        walls: dict[str, list[float]] = {"three commands": [], "one command": []}
        for i in range(args.pairs):
            walls["three commands"].append(by_hand(hosts, folder, f"hand{i}", mission))
            walls["one command"].append(by_deployment(hosts, folder, f"deploy{i}", mission, scheduler))
            print(f"pair {i + 1}: three commands {walls['three commands'][-1]:.1f} s, one command "
                  f"{walls['one command'][-1]:.1f} s", flush=True)
        ratio = statistics.median(walls["one command"]) / statistics.median(walls["three commands"])
        print(f"team300, {args.steps} lockstep cycles: one command / three commands = {ratio:.2f} (medians)")
    finally:
        hosts.close()


if __name__ == "__main__":
    main()
