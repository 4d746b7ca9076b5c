"""deploy/MULTI_MACHINE.md's three machines, with their routers on loopback ports, started by the three `prl up`
commands as written and by one deployment file (`prl up --deploy FILE --machine NAME` on each): the world machine's
summary holds every UAV's final q-values (gathered over zenoh) and equals the in-process runner in lockstep; the
agent machines end with exit 0 and print their UAVs' summary; only the world machine records."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from tests.support.cluster import PRL, free_endpoint, stop_all

STEPS, TEST_STEPS, SEED = 200, 20, 0


DEPLOYMENT = """run = "mission1"

[machines.A]
listen = "{a}"
runs = ["world", "recorder"]

[machines.B]
listen = "{b}"
uavs = "1,2"

[machines.C]
listen = "{c}"
uavs = "3"
"""


def planned(args: list[str], out: Path) -> list[list[str]]:
    """The command lines `prl up ARGS --dry-run --json` plans, without the deployment's fingerprint."""
    plan = json.loads(subprocess.run([*PRL, "up", *args, "--out", str(out), "--dry-run", "--json"], check=True,
                                     capture_output=True, text=True, timeout=60).stdout)
    out = []
    for process in plan["processes"]:
        argv = process["argv"]
        drop = {i for i, arg in enumerate(argv) if arg.startswith("run.deployment=")}
        out.append([arg for i, arg in enumerate(argv) if i not in drop and i + 1 not in drop])
    return out


def test_the_documented_three_machine_mission_completes_everywhere(tmp_path):
    """The mission runs from the deployment file; the file plans, on each machine, exactly the processes of the
    documented commands (their command lines, but the deployment's fingerprint every process is given)."""
    from agent.labels import load_labels
    from common.config import load_scenario
    from prl.experiments.runner import RunBatch

    a, b, c = free_endpoint(), free_endpoint(), free_endpoint()
    mission = ["--clock", "lockstep", "--steps", str(STEPS), "--set", f"run.test_steps={TEST_STEPS}"]
    common = ["--run", "mission1", *mission]
    commands = {
        "A": ["paper", *common, "--listen", a, "--no-agents"],
        "B": ["paper", *common, "--agents", "1,2", "--no-world", "--listen", b, "--link", a],
        "C": ["paper", *common, "--agents", "3", "--no-world", "--listen", c, "--link", a],
    }
    deployment = tmp_path / "mission1.toml"
    deployment.write_text(DEPLOYMENT.format(a=a, b=b, c=c))
    machines = {m: ["paper", *mission, "--deploy", str(deployment), "--machine", m] for m in commands}
    for m in machines:
        assert planned(machines[m], tmp_path / m) == planned(commands[m], tmp_path / m), m
    procs = {m: subprocess.Popen([*PRL, "up", *args, "--out", str(tmp_path / m)], stdout=open(tmp_path / f"{m}.out", "wb"),
                                 stderr=open(tmp_path / f"{m}.err", "wb"), stdin=subprocess.DEVNULL)
             for m, args in machines.items()}
    try:
        codes = {m: p.wait(180) for m, p in procs.items()}
    finally:
        stop_all(list(procs.values()))
    output = {m: (tmp_path / f"{m}.out").read_text() + (tmp_path / f"{m}.err").read_text() for m in machines}
    assert codes == {"A": 0, "B": 0, "C": 0}, output

    s = load_scenario("paper").replace(**{"run.clock": "lockstep", "run.train_steps": STEPS,
                                          "run.test_steps": TEST_STEPS, "run.seed": SEED})
    team = RunBatch(s, load_labels(s), [SEED], [s.learning.td_lambda])
    for _ in range(STEPS):
        team.cycle()
    summary = json.loads((tmp_path / "A" / "summary.json").read_text())
    assert set(summary["q"]) == {"1", "2", "3"}, summary
    for k in (1, 2, 3):
        assert summary["q"][str(k)]["motion"] == team.agents.motion.q[k - 1].tolist()
        assert summary["q"][str(k)]["sensor"] == team.agents.sensor.q[k - 1].tolist()
    for m, uavs in (("B", {"1", "2"}), ("C", {"3"})):
        assert "UAV " + sorted(uavs)[0] + ": sensor q" in output[m], output[m]
        assert set(json.loads((tmp_path / m / "summary.json").read_text())["q"]) == uavs
    assert len(list((tmp_path / "A").glob("*.mcap"))) == 1
    assert not list((tmp_path / "B").glob("*.mcap")) and not list((tmp_path / "C").glob("*.mcap"))
    # the deployment is part of the mission's identity and its summary
    assert set(summary["deployment"]["machines"]) == {"A", "B", "C"} and summary["deployment"]["machine"] == "A"
    assert summary["deployment"]["machines"]["B"]["uavs"] == "1-2"



def test_one_command_runs_every_machines_part_on_its_dask_worker(tmp_path):
    """`prl up --deploy FILE --scheduler ADDRESS`: each machine's part runs on the Dask worker named after it (three
    workers on 127.0.0.1), the head writes one summary of every part, and the world machine's q-values equal the
    in-process runner; a deployment naming a machine with no worker is refused before anything starts."""
    import sys
    import time

    distributed = pytest.importorskip("distributed")
    from agent.labels import load_labels
    from common.config import load_scenario
    from prl.experiments.runner import RunBatch

    a, b, c = free_endpoint(), free_endpoint(), free_endpoint()
    deployment = tmp_path / "mission1.toml"
    deployment.write_text(DEPLOYMENT.format(a=a, b=b, c=c))
    dask = str(Path(sys.executable).parent / "dask")
    with distributed.LocalCluster(n_workers=0, processes=True, host="127.0.0.1", scheduler_port=0,
                                  dashboard_address="127.0.0.1:0") as cluster:
        address = cluster.scheduler_address
        workers = [subprocess.Popen([dask, "worker", address, "--name", m, "--nthreads", "1", "--host", "127.0.0.1",
                                     "--dashboard-address", "127.0.0.1:0", "--no-nanny"], stdout=subprocess.DEVNULL,
                                    stderr=open(tmp_path / f"worker-{m}.log", "wb"), stdin=subprocess.DEVNULL)
                   for m in ("A", "B")]
        try:
            with distributed.Client(address) as client:
                client.wait_for_workers(2, timeout=60)
            refused = subprocess.run([*PRL, "up", "paper", "--deploy", str(deployment), "--scheduler", address,
                                      "--out", str(tmp_path / "refused")], capture_output=True, text=True, timeout=60)
            assert refused.returncode == 2 and "no Dask worker named C" in refused.stderr, refused.stderr
            assert not (tmp_path / "refused").exists()
            workers.append(subprocess.Popen([dask, "worker", address, "--name", "C", "--nthreads", "1", "--host",
                                             "127.0.0.1", "--dashboard-address", "127.0.0.1:0", "--no-nanny"], stdout=subprocess.DEVNULL,
                                            stderr=open(tmp_path / "worker-C.log", "wb"), stdin=subprocess.DEVNULL))
            with distributed.Client(address) as client:
                client.wait_for_workers(3, timeout=60)
            started = time.monotonic()
            done = subprocess.run([*PRL, "up", "paper", "--clock", "lockstep", "--steps", str(STEPS), "--set",
                                   f"run.test_steps={TEST_STEPS}", "--deploy", str(deployment), "--scheduler", address,
                                   "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=240)
            wall = time.monotonic() - started
        finally:
            stop_all(workers)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    summary = json.loads((tmp_path / "out" / "deployment-summary.json").read_text())
    assert summary["exit"] == 0 and summary["lost"] == [] and set(summary["parts"]) == {"A", "B", "C"}
    assert all(part["exit"] == 0 for part in summary["parts"].values())
    s = load_scenario("paper").replace(**{"run.clock": "lockstep", "run.train_steps": STEPS,
                                          "run.test_steps": TEST_STEPS, "run.seed": SEED})
    team = RunBatch(s, load_labels(s), [SEED], [s.learning.td_lambda])
    for _ in range(STEPS):
        team.cycle()
    world = summary["parts"]["A"]["summary"]
    for k in (1, 2, 3):
        assert world["q"][str(k)]["motion"] == team.agents.motion.q[k - 1].tolist()
    print(f"\nDEPLOY one command through Dask: {wall:.1f} s wall for the three machines' parts")
