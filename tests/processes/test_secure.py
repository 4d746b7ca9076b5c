"""The secure deployment profile: mutual TLS, user/password login and access control on 127.0.0.1.

A client without credentials, with a certificate from another CA or with a wrong password is refused;
agent 1 publishing on UAV 2's command key has no effect (the world never applies it: the mission equals
the in-process run bit for bit, while the same forgery without the profile does change it); and
`prl up --secure` runs a recorded mission end to end."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import threading
import time
from importlib import resources
from pathlib import Path

import pytest
import zenoh

from common import keys
from common.messages import CommandBundle, Limits, SensorsBundle
from common.zenoh_config import load_config
from prl.experiments.runner import RunBatch
from tests.support.cluster import PRL, cluster, free_endpoint

RUN = "sec1"
STEPS = 80


def make_certs(folder: Path, ca_name: str = "prl-ca", identities: str = "") -> Path:
    script = resources.files("common.zenoh_configs").joinpath("make_certs.sh")
    subprocess.run(["bash", str(script), str(folder), ca_name], check=True, capture_output=True, timeout=120,
                   env={**os.environ, "IDENTITIES": identities})
    return folder


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    if shutil.which("openssl") is None:
        pytest.skip("openssl is needed to make the test certificates")
    return make_certs(tmp_path_factory.mktemp("certs") / "good")


@pytest.fixture(scope="module")
def host_certs(tmp_path_factory):
    if shutil.which("openssl") is None:
        pytest.skip("openssl is needed to make the test certificates")
    return make_certs(tmp_path_factory.mktemp("certs") / "hosts", identities="host-1-2")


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


def forge_commands(session, stop: threading.Event, victim: int, own: list[int]) -> list[int]:
    """With the credentials of the process carrying `own`, answer every sensor bundle of lone UAV `victim` at once
    with a forged command for it for the same cycle and phase, so it races ahead of the real agent's: by key (on the
    victim's key, claiming its sender) and by row (on its own key, as itself, a row for the victim)."""
    pubs = [(session.declare_publisher(keys.cmd(RUN, uavs)), keys.identity_of(uavs)) for uavs in ([victim], own)]
    sent = [0]

    def on_sensors(sample) -> None:
        bundle = SensorsBundle.decode(sample.payload.to_bytes(), Limits(3, 6, 2.0))
        phase = bundle.rows[0].phase
        row = CommandBundle.row(victim, (phase, [0.0, 0.0], -1 if phase == "move" else 0))
        for pub, sender in pubs:
            pub.put(CommandBundle.encode_row((RUN, sender, bundle.step, sent[0], bundle.sim_time, time.time()),
                                             ([row],)))
        sent[0] += 1

    sub = session.declare_subscriber(keys.sensors(RUN, victim), on_sensors)
    stop.wait(120)
    sub.undeclare()
    for pub, _ in pubs:
        pub.undeclare()
    return sent


def mission_with_forger(tmp_path: Path, certs: Path | None, forger_config, victim: int = 2, own: tuple = (1,),
                        processes: tuple[str, ...] = ("1", "2", "3")) -> tuple[dict, int, str]:
    """A paper mission of agent processes hosting `processes` (--uav each) while a forger with the credentials of
    the process carrying `own` commands UAV `victim`: the checkpoints, the forgeries sent, the world's log."""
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
            forger = threading.Thread(target=lambda: sent.append(forge_commands(session, stop, victim, list(own))))
            forger.start()
            time.sleep(0.3)
            world = c.start("world", "world", *args, "--connect", c.endpoint, *secure)
            agents = [c.start(f"agents-{uavs}", "agent", *args, "--connect", c.endpoint, "--uav", uavs, *secure,
                              "--checkpoint-dir", str(tmp_path)) for uavs in processes]
            assert c.wait(world, 120) == 0, c.log("world")[-2000:]
            for a in agents:
                assert c.wait(a, 30) == 0
            stop.set()
            forger.join(30)
            log = c.log("world")
    return {k: json.loads((tmp_path / f"uav-{k}.ckpt.json").read_text()) for k in (1, 2, 3)}, sent[0][0], log


def reference(paper, labels) -> RunBatch:
    team = RunBatch(paper.replace(**{"run.seed": 3}), labels, [3], [0.0])
    for _ in range(STEPS):
        team.cycle()
    return team


ROW_REFUSED = "CommandBundle.rows[0].uav: UAV {victim} is not one of this key's UAVs ({own})"


def test_agent_1_cannot_command_uav_2(certs, tmp_path, paper, labels):
    ckpts, sent, log = mission_with_forger(
        tmp_path, certs, lambda ep: load_config("client", connect=[ep], certs=certs, identity="agent-1"))
    team = reference(paper, labels)
    assert sent >= STEPS   # the forger saw UAV 2's sensors (subscribing is allowed) and answered each one
    for k in (1, 2, 3):
        assert ckpts[k]["q_motion"] == team.agents.motion.q[k - 1].tolist(), f"UAV {k} was steered by the forger"
    assert ROW_REFUSED.format(victim=2, own=1) in log       # by key: the router dropped it; by row: the world


def test_a_host_cannot_command_a_uav_it_does_not_carry(host_certs, tmp_path, paper, labels):
    """The credentials of the host of UAVs 1 and 2 grant their keys only: its forged commands for UAV 3, on UAV 3's
    key (the router drops them) or as a row of its own bundle (the world refuses and counts them), never reach the
    world's physics, and the mission (a host of 1-2 and a lone agent 3) equals the in-process run."""
    ckpts, sent, log = mission_with_forger(
        tmp_path, host_certs, lambda ep: load_config("client", connect=[ep], certs=host_certs, identity="host-1-2"),
        victim=3, own=(1, 2), processes=("1-2", "3"))
    team = reference(paper, labels)
    assert sent >= STEPS
    for k in (1, 2, 3):
        assert ckpts[k]["q_motion"] == team.agents.motion.q[k - 1].tolist(), f"UAV {k} was steered by the forger"
    assert ROW_REFUSED.format(victim=3, own="1-2") in log


def test_without_the_profile_the_same_forgery_takes_effect(tmp_path, paper, labels):
    """In open mode the router checks nothing: a command on UAV 2's key claiming its sender steers it; a row for
    UAV 2 in agent 1's bundle is still refused, by the world."""
    ckpts, sent, log = mission_with_forger(tmp_path, None, lambda ep: load_config("client", connect=[ep]))
    team = reference(paper, labels)
    assert sent >= STEPS
    assert ckpts[2]["q_motion"] != team.agents.motion.q[1].tolist(), "the control forgery had no effect"
    assert ROW_REFUSED.format(victim=2, own=1) in log


def test_prl_up_secure_runs_a_recorded_mission(tmp_path):
    out = tmp_path / "out"
    result = subprocess.run([*PRL, "up", "--secure", "--clock", "lockstep", "--steps", "60", "--set",
                             "run.test_steps=10", "--out", str(out)], capture_output=True, text=True, timeout=180)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "mission done" in result.stdout and "tls/127.0.0.1" in result.stderr
    assert (out / "certs" / "ca.pem").is_file() and json.loads((out / "summary.json").read_text())["train_steps"] == 60
    assert not (out / "certs" / "ca.key").exists() and (out / "certs.ca" / "ca.key").is_file()   # the CA's own folder
    assert "nothing lost" in (out / "logs" / "recorder.log").read_text()


def test_the_ca_key_stays_in_its_own_folder_and_no_node_needs_it(tmp_path):
    if shutil.which("openssl") is None:
        pytest.skip("openssl is needed to make the test certificates")
    certs = make_certs(tmp_path / "certs")
    assert not (certs / "ca.key").exists() and (tmp_path / "certs.ca" / "ca.key").is_file()
    machine = tmp_path / "machine"
    nodes = ["supervisor", "router", "recorder", "world", "agent-1", "agent-2", "agent-3"]
    made = subprocess.run([*PRL, "certs", "machine", *nodes, "--from", str(certs), "--to", str(machine)],
                          capture_output=True, text=True, timeout=60)
    assert made.returncode == 0, made.stderr
    assert sorted(p.name for p in machine.iterdir()) == sorted(
        ["ca.pem", "users.txt", *(f"{n}{ext}" for n in nodes for ext in (".pem", ".key", ".password"))])
    refused = subprocess.run([*PRL, "certs", "machine", "agent-9", "--from", str(certs), "--to", str(tmp_path / "x")],
                             capture_output=True, text=True, timeout=60)
    assert refused.returncode == 2 and "agent-9.pem" in refused.stderr and not (tmp_path / "x").exists()

    shutil.rmtree(tmp_path / "certs.ca")            # the CA goes offline: the mission must not need its key
    out = tmp_path / "out"
    result = subprocess.run([*PRL, "up", "--secure", "--certs", str(machine), "--clock", "lockstep", "--steps", "30",
                             "--set", "run.test_steps=5", "--out", str(out)], capture_output=True, text=True,
                            timeout=180)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "made certificates" not in result.stderr and not list(tmp_path.rglob("ca.key"))
