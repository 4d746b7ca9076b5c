"""The distributed runtime across three "machines": network namespaces A, B and C joined by veth pairs
(A <-> B and A <-> C, no IP forwarding, so B and C reach each other only through the routers).

One `prl router` per namespace, B's and C's linked to A's; the world runs in A, agents 1 and 2 in B and
agent 3 in C, each a client of its own namespace's router only. A lockstep mission ends with every
agent's checkpoint equal, bit for bit, to the single-host in-process runner's q-values for the same seed.

Needs root and `ip netns` (skipped otherwise). Only addresses inside the namespaces the test creates
(10.213.1.0/30, 10.213.2.0/30 and each namespace's own 127.0.0.1) are used; the host's interfaces,
routes and firewall are never touched. Processes are ended by PID and namespaces deleted even on failure.
"""

from __future__ import annotations

import json

import pytest

from tests.support.netns import addr, ip, make_hosts, tx_bytes

STEPS, TEST_STEPS, SEED, RUN = 150, 20, 7, "mh1"
PORT = 7447
# veth pairs: (namespace, its end, its address/prefix, peer namespace, peer's end, peer's address/prefix)
LINKS = [("a", "vab", "10.213.1.1/30", "b", "vba", "10.213.1.2/30"),
         ("a", "vac", "10.213.2.1/30", "c", "vca", "10.213.2.2/30")]
LOCAL = f"tcp/127.0.0.1:{PORT}"   # every namespace's own loopback


@pytest.fixture
def hosts(tmp_path):
    yield from make_hosts(tmp_path, ("a", "b", "c"), LINKS)


def reference_q():
    """UAV k's final (q_motion, q_sensor) from the single-host in-process runner."""
    from agent.labels import load_labels
    from common.config import load_scenario
    from prl.experiments.runner import RunBatch

    s = load_scenario("paper").replace(**{"run.clock": "lockstep", "run.train_steps": STEPS,
                                          "run.test_steps": TEST_STEPS, "run.seed": SEED})
    team = RunBatch(s, load_labels(s), [SEED], [s.learning.td_lambda])
    for _ in range(STEPS):
        team.cycle()
    return {k: (team.agents.motion.q[k - 1].tolist(), team.agents.sensor.q[k - 1].tolist()) for k in (1, 2, 3)}


def test_lockstep_across_three_namespaces_equals_in_process(hosts, tmp_path):
    a_b, a_c = addr(LINKS[0][2]), addr(LINKS[1][2])
    b_a, c_a = addr(LINKS[0][5]), addr(LINKS[1][5])

    # the layout really is three hosts: A reaches B and C, B and C do not reach each other directly
    for ns, target, dev in (("b", a_b, "vba"), ("c", a_c, "vca"), ("a", b_a, "vab"), ("a", c_a, "vac")):
        route = ip("-n", hosts.ns(ns), "route", "get", target)
        assert route.returncode == 0 and f"dev {dev}" in route.stdout, f"{ns} -> {target}: {route}"
    for ns, target in (("b", c_a), ("c", b_a)):
        route = ip("-n", hosts.ns(ns), "route", "get", target)
        assert route.returncode != 0, f"{ns} has a direct route to {target}: {route.stdout}"

    hosts.router("a", [f"tcp/{a_b}:{PORT}", f"tcp/{a_c}:{PORT}", LOCAL])
    hosts.router("b", [f"tcp/{b_a}:{PORT}", LOCAL], [f"tcp/{a_b}:{PORT}"])
    hosts.router("c", [f"tcp/{c_a}:{PORT}", LOCAL], [f"tcp/{a_c}:{PORT}"])

    common = ["--set", "run.clock=lockstep", "--set", f"run.test_steps={TEST_STEPS}", "--steps", str(STEPS),
              "--seed", str(SEED), "--run", RUN, "--connect", LOCAL]
    out = tmp_path / "out"
    world = hosts.start("a", "world", "world", *common, "--out", str(out))
    agents = {k: hosts.start(ns, f"agent-{k}", "agent", *common, "--uav", str(k),
                             "--checkpoint", str(out / f"uav-{k}.json"))
              for k, ns in ((1, "b"), (2, "b"), (3, "c"))}

    expected = reference_q()   # computed while the mission runs

    assert hosts.wait(world, 120) == 0, f"world failed:\n{hosts.tail('world')}"
    for k, proc in agents.items():
        assert hosts.wait(proc, 30) == 0, f"agent {k} failed:\n{hosts.tail(f'agent-{k}')}"
    for warning in ("starting without agents", "no command from agents"):
        assert warning not in hosts.log("world"), f"world: {warning!r}:\n{hosts.tail('world')}"
    for ns, dev in (("a", "vab"), ("b", "vba"), ("a", "vac"), ("c", "vca")):   # the mission crossed both links
        sent = tx_bytes(hosts.ns(ns), dev)
        assert sent > 50_000, f"only {sent} bytes sent on {dev} in {ns}"

    for k in (1, 2, 3):
        path = out / f"uav-{k}.json"
        assert path.exists(), f"no checkpoint from agent {k}:\n{hosts.tail(f'agent-{k}')}"
        ckpt = json.loads(path.read_text())
        q_motion, q_sensor = expected[k]
        assert ckpt["step"] == STEPS, f"agent {k} stopped at cycle {ckpt['step']}:\n{hosts.tail(f'agent-{k}')}"
        assert ckpt["q_motion"] == q_motion, f"agent {k}: q_motion {ckpt['q_motion']} != in-process {q_motion}"
        assert ckpt["q_sensor"] == q_sensor, f"agent {k}: q_sensor {ckpt['q_sensor']} != in-process {q_sensor}"


def test_team30_in_two_hosts_across_namespaces_equals_in_process(hosts, tmp_path):
    """The large-team case: the world in A, an agent host of UAVs 1-15 in B and one of 16-30 in C, each through
    its own namespace's router; every UAV's final q-values and the mission's averages equal the in-process run."""
    from agent.labels import load_labels
    from common.config import load_scenario
    from prl.experiments.runner import RunBatch
    from prl.experiments.train import run_train

    steps, test_steps = 40, 10
    a_b, a_c = addr(LINKS[0][2]), addr(LINKS[1][2])
    b_a, c_a = addr(LINKS[0][5]), addr(LINKS[1][5])
    hosts.router("a", [f"tcp/{a_b}:{PORT}", f"tcp/{a_c}:{PORT}", LOCAL])
    hosts.router("b", [f"tcp/{b_a}:{PORT}", LOCAL], [f"tcp/{a_b}:{PORT}"])
    hosts.router("c", [f"tcp/{c_a}:{PORT}", LOCAL], [f"tcp/{a_c}:{PORT}"])
    common = ["team30", "--set", "run.clock=lockstep", "--set", f"run.test_steps={test_steps}", "--steps",
              str(steps), "--run", RUN, "--connect", LOCAL]
    out = tmp_path / "out"
    world = hosts.start("a", "world", "world", *common, "--out", str(out))
    agents = {spec: hosts.start(ns, f"host-{spec}", "agent", *common, "--uav", spec, "--checkpoint-dir",
                                str(out / "ckpt")) for spec, ns in (("1-15", "b"), ("16-30", "c"))}
    scenario = load_scenario("team30", {"run.clock": "lockstep", "run.train_steps": steps,
                                        "run.test_steps": test_steps})
    team = RunBatch(scenario, load_labels(scenario), [scenario.run.seed], [scenario.learning.td_lambda])
    for _ in range(steps):
        team.cycle()
    reference = run_train(scenario, tmp_path / "in-process")
    assert hosts.wait(world, 180) == 0, f"world failed:\n{hosts.tail('world')}"
    for spec, proc in agents.items():
        assert hosts.wait(proc, 30) == 0, f"host {spec} failed:\n{hosts.tail(f'host-{spec}')}"
    for warning in ("starting without agents", "no command from agents"):
        assert warning not in hosts.log("world"), f"world: {warning!r}:\n{hosts.tail('world')}"
    for k in range(1, 31):
        ckpt = json.loads((out / "ckpt" / f"uav-{k}.ckpt.json").read_text())
        assert ckpt["q_motion"] == team.agents.motion.q[k - 1].tolist(), f"UAV {k}: q_motion differs"
        assert ckpt["q_sensor"] == team.agents.sensor.q[k - 1].tolist(), f"UAV {k}: q_sensor differs"
    result = json.loads((out / "world-result.json").read_text())
    assert result["avg_reward_train"] == reference["avg_reward_train"]
    assert result["avg_reward_test"] == reference["avg_reward_test"]
