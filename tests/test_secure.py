"""The secure deployment profile: mutual TLS, user/password login and access control on 127.0.0.1.

A client without credentials, with a certificate from another CA or with a wrong password is refused;
agent 1 publishing on UAV 2's command key has no effect (the world never applies it: the mission equals
the in-process run bit for bit, while the same forgery without the profile does change it); and
`prl up --secure` runs a recorded mission end to end."""

from __future__ import annotations

import json
import shutil
import subprocess
import threading
import time
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import zenoh
from cluster import PRL, cluster, free_endpoint

from common import keys
from common.bus import load_config
from common.messages import Command, Limits, Sensors
from prl.runner import RunBatch

RUN = "sec1"
STEPS = 80


def make_certs(folder: Path, ca_name: str = "prl-ca") -> Path:
    script = resources.files("prl.zenoh_configs").joinpath("make_certs.sh")
    subprocess.run(["bash", str(script), str(folder), ca_name], check=True, capture_output=True, timeout=120)
    return folder


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    if shutil.which("openssl") is None:
        pytest.skip("openssl is needed to make the test certificates")
    return make_certs(tmp_path_factory.mktemp("certs") / "good")


def tls_endpoint() -> str:
    return free_endpoint().replace("tcp/", "tls/")


def secure_router(c, certs: Path):
    c.endpoint = tls_endpoint()
    c.start("router", "router", "--listen", c.endpoint, "--secure", str(certs))
    c.wait_for_log("router", "READY", 20)


def opens(config) -> bool:
    try:
        session = zenoh.open(config)
    except zenoh.ZError:
        return False
    session.close()
    return True


def test_only_the_right_ca_and_password_get_in(certs, tmp_path):
    other = make_certs(tmp_path / "other", "another-ca")
    wrong_password = tmp_path / "wrong"
    shutil.copytree(certs, wrong_password)
    (wrong_password / "agent-1.password").write_text("not-the-password")
    with cluster(tmp_path) as c:
        secure_router(c, certs)
        assert opens(load_config("client", connect=[c.endpoint], certs=certs, identity="agent-1"))
        for bad in (other, wrong_password):
            assert not opens(load_config("client", connect=[c.endpoint], certs=bad, identity="agent-1")), bad
        plain = load_config("client", connect=[c.endpoint.replace("tls/", "tcp/")])
        assert not opens(plain)


def forge_commands(session, stop: threading.Event) -> list[int]:
    """With agent 1's credentials, answer every sensor message of UAV 2 at once with a forged command for UAV 2
    (claiming to be agent 2) for the same cycle and phase, so it races ahead of the real agent's."""
    pub = session.declare_publisher(keys.cmd(RUN, 2))
    sent = [0]

    def on_sensors(sample) -> None:
        msg = Sensors.decode(sample.payload.to_bytes(), Limits(3, 6, 2.0))
        pub.put(Command(run=RUN, sender="agent-2", step=msg.step, seq=sent[0], sim_time=msg.sim_time,
                        wall_time=time.time(), phase=msg.phase, destination=np.array([0.0, 0.0]),
                        aim=-1 if msg.phase == "move" else 0).encode())
        sent[0] += 1

    sub = session.declare_subscriber(keys.sensors(RUN, 2), on_sensors)
    stop.wait(120)
    sub.undeclare()
    pub.undeclare()
    return sent


def mission_with_forger(tmp_path: Path, certs: Path | None, forger_config) -> tuple[dict, int]:
    args = ["--set", "run.clock=lockstep", "--set", "run.test_steps=0", "--steps", str(STEPS), "--seed", "3",
            "--run", RUN]
    with cluster(tmp_path) as c:
        if certs is None:
            c.router()
        else:
            secure_router(c, certs)
        secure = ["--secure", str(certs)] if certs is not None else []
        stop, sent = threading.Event(), []
        with zenoh.open(forger_config(c.endpoint)) as session:
            forger = threading.Thread(target=lambda: sent.append(forge_commands(session, stop)))
            forger.start()
            time.sleep(0.3)
            world = c.start("world", "world", *args, "--connect", c.endpoint, *secure)
            agents = [c.start(f"agent-{k}", "agent", *args, "--connect", c.endpoint, "--uav", str(k), *secure,
                              "--checkpoint", str(tmp_path / f"uav-{k}.json")) for k in (1, 2, 3)]
            assert c.wait(world, 120) == 0, c.log("world")[-2000:]
            for a in agents:
                assert c.wait(a, 30) == 0
            stop.set()
            forger.join(30)
    return {k: json.loads((tmp_path / f"uav-{k}.json").read_text()) for k in (1, 2, 3)}, sent[0][0]


def reference(paper, labels) -> RunBatch:
    team = RunBatch(paper.replace(**{"run.seed": 3}), labels, [3], [0.0])
    for _ in range(STEPS):
        team.cycle()
    return team


def test_agent_1_cannot_command_uav_2(certs, tmp_path, paper, labels):
    ckpts, sent = mission_with_forger(
        tmp_path, certs, lambda ep: load_config("client", connect=[ep], certs=certs, identity="agent-1"))
    team = reference(paper, labels)
    assert sent >= STEPS   # the forger saw UAV 2's sensors (subscribing is allowed) and answered each one
    for k in (1, 2, 3):
        assert ckpts[k]["q_motion"] == team.agents.motion.q[k - 1].tolist(), f"UAV {k} was steered by the forger"


def test_without_the_profile_the_same_forgery_takes_effect(tmp_path, paper, labels):
    ckpts, sent = mission_with_forger(tmp_path, None, lambda ep: load_config("client", connect=[ep]))
    team = reference(paper, labels)
    assert sent >= STEPS
    assert ckpts[2]["q_motion"] != team.agents.motion.q[1].tolist(), "the control forgery had no effect"


def test_prl_up_secure_runs_a_recorded_mission(tmp_path):
    out = tmp_path / "out"
    result = subprocess.run([*PRL, "up", "--secure", "--clock", "lockstep", "--steps", "60", "--set",
                             "run.test_steps=10", "--out", str(out)], capture_output=True, text=True, timeout=180)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "mission done" in result.stdout and "tls/127.0.0.1" in result.stderr
    assert (out / "certs" / "ca.pem").is_file() and json.loads((out / "summary.json").read_text())["train_steps"] == 60
    assert "nothing lost" in (out / "logs" / "recorder.log").read_text()
