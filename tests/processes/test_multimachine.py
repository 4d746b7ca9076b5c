"""deploy/MULTI_MACHINE.md's three machines, with their routers on loopback ports, started by the three `prl up`
commands as written and by one deployment file (`prl up --deploy FILE --machine NAME` on each): the world machine's
summary holds every UAV's final q-values (gathered over zenoh) and equals the in-process runner in lockstep; the
agent machines end with exit 0 and print their UAVs' summary; only the world machine records."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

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

