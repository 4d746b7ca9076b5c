"""deploy/MULTI_MACHINE.md's three machines: one deployment file plans, on each machine (`prl up --deploy FILE
--machine NAME`), exactly the processes of the three hand-written `prl up` commands. The missions themselves run
across three network namespaces, part by part and through Dask workers, in test_multimachine_netns.py."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from tests.support.cluster import PRL, free_endpoint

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


def test_the_deployment_file_plans_on_each_machine_exactly_the_documented_commands(tmp_path):
    """Their command lines, but the deployment's fingerprint every process is given; the mission itself runs across
    three namespaces from this file in test_multimachine_netns.py."""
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
    for m in commands:
        machine = ["paper", *mission, "--deploy", str(deployment), "--machine", m]
        assert planned(machine, tmp_path / m) == planned(commands[m], tmp_path / m), m
