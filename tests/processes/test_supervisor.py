"""`prl up` as a user runs it: every process starts, steps advance, Ctrl-C stops everything with exit 0,
and an agent killed with SIGKILL is restarted, resumes from its checkpoint and the mission completes."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time

from tests.support.cluster import PRL, assert_lost_and_back, checkpoint_step, pids, reap, start_up, stop_up_after, wait_until


def test_up_runs_every_process_and_stops_cleanly_on_sigint(tmp_path):
    proc, err = start_up(tmp_path, "--clock", "async", "--steps", "100000", "--set", "run.time_scale=100",
                         "--set", "run.checkpoint_every=20")
    ckpts = tmp_path / "out" / "checkpoints"
    try:
        wait_until(lambda: all(checkpoint_step(ckpts / f"uav-{k}.ckpt.json") >= 20 for k in (1, 2, 3)), 60,
                   "three agents past cycle 20", proc, err)
        wait_until(lambda: all(pids(err, n) for n in ("router", "world", "agent-1", "agent-2", "agent-3")), 20,
                   "a status line with every process", proc, err)
        children = {n: pids(err, n)[-1] for n in ("router", "world", "agent-1", "agent-2", "agent-3")}
        stopped_at = time.monotonic()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(20) == 0, err.read_text()[-3000:]
        assert time.monotonic() - stopped_at < 15
    finally:
        reap(proc)
    for name, pid in children.items():
        try:
            os.kill(pid, 0)
            raise AssertionError(f"{name} (pid {pid}) still running after prl up exited")
        except ProcessLookupError:
            pass
    for name in ("router", "world", "agent-1", "agent-2", "agent-3"):
        assert (tmp_path / "out" / "logs" / f"{name}.log").is_file()
    assert all(checkpoint_step(ckpts / f"uav-{k}.ckpt.json") >= 20 for k in (1, 2, 3))


def test_killed_agent_is_restarted_resumes_and_the_mission_completes(tmp_path):
    proc, err = start_up(tmp_path, "--clock", "async", "--steps", "400", "--set", "run.time_scale=60",
                         "--set", "run.test_steps=30", "--set", "run.checkpoint_every=10")
    ckpt = tmp_path / "out" / "checkpoints" / "uav-2.ckpt.json"
    try:
        wait_until(lambda: checkpoint_step(ckpt) >= 30 and pids(err, "agent-2"), 60, "agent 2 past cycle 30",
                   proc, err)
        q_before = json.loads(ckpt.read_text())["q_motion"]
        killed = time.monotonic()
        os.kill(pids(err, "agent-2")[-1], signal.SIGKILL)
        wait_until(lambda: "restarting agent-2" in err.read_text(), 20, "agent 2 restarted", proc, err)
        recovery = time.monotonic() - killed
        assert proc.wait(90) == 3, err.read_text()[-3000:]       # incomplete: UAV 2 missed some cycles
    finally:
        reap(proc)
    log = (tmp_path / "out" / "logs" / "agent-2.restart1.log").read_text()   # each start logs to a file of its own
    resumed = re.search(r"resumed from .* at cycle (\d+)", log)
    assert resumed and int(resumed.group(1)) >= 30, log[-2000:]
    assert "restarting agent-2" in err.read_text()
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["train_steps"] == 400 and set(summary["q"]) == {"1", "2", "3"}
    assert any(q != 0 for q in summary["q"]["2"]["motion"]) and any(q != 0 for q in q_before)
    assert_lost_and_back(summary, {2}, 3)
    assert recovery < 2.0, recovery
    print(f"\nFAULT SIGKILL agent: restarted in {recovery:.2f} s, resumed at cycle {resumed.group(1)}")


def test_a_killed_host_is_restarted_and_every_uav_it_carries_resumes(tmp_path):
    """team10 in two hosts of 5: host-1-5 SIGKILLed mid-mission is restarted and all five of its UAVs resume their
    q-values from their checkpoints; the status names one row per process and the team line."""
    proc, err = start_up(tmp_path, "team10", "--agents-per-process", "5", "--clock", "async", "--steps", "400",
                         "--set", "run.time_scale=60", "--set", "run.test_steps=30", "--set", "run.checkpoint_every=10")
    ckpts = tmp_path / "out" / "checkpoints"
    try:
        wait_until(lambda: all(checkpoint_step(ckpts / f"uav-{k}.ckpt.json") >= 30 for k in range(1, 6))
                   and pids(err, "host-1-5"), 60, "host 1-5 past cycle 30", proc, err)
        q_before = {k: json.loads((ckpts / f"uav-{k}.ckpt.json").read_text())["q_motion"] for k in range(1, 6)}
        os.kill(pids(err, "host-1-5")[-1], signal.SIGKILL)
        wait_until(lambda: "restarting host-1-5" in err.read_text(), 20, "host 1-5 restarted", proc, err)
        assert proc.wait(90) == 3, err.read_text()[-3000:]       # incomplete: UAVs 1-5 missed some cycles
    finally:
        reap(proc)
    text = err.read_text()
    assert "10 agents here in 2 agent processes of up to 5 UAVs" in text
    assert re.search(r"host-6-10 \w+ \([^)]*\) pid=\d+ restarts=0 alive=yes", text)
    assert "team: cycle" in text
    log = (tmp_path / "out" / "logs" / "host-1-5.restart1.log").read_text()
    for k in range(1, 6):
        resumed = re.search(rf"UAV {k} resumed from .* at cycle (\d+)", log)
        assert resumed and int(resumed.group(1)) >= 30, log[-2000:]
        assert any(q != 0 for q in q_before[k])
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["train_steps"] == 400 and set(summary["q"]) == {str(k) for k in range(1, 11)}
    assert_lost_and_back(summary, {1, 2, 3, 4, 5}, 10)


def test_a_process_that_keeps_crashing_makes_up_exit_1_naming_it(tmp_path):
    """A world that crashes at every start (its checkpoint folder is a file, so saving fails) is restarted
    `--max-restarts` times, then the mission stops with exit 1."""
    proc, err = start_up(tmp_path, "--clock", "lockstep", "--steps", "100000", "--max-restarts", "1",
                         "--no-record", "--set", "run.checkpoint_every=1")
    try:
        wait_until(lambda: (tmp_path / "out" / "mission.json").is_file(), 20, "the mission claimed", proc, err)
        (tmp_path / "out" / "checkpoints").mkdir(exist_ok=True)
        (tmp_path / "out" / "checkpoints" / "world.ckpt.tmp").mkdir()   # the world's atomic save cannot write
        assert proc.wait(90) == 1
    finally:
        reap(proc)
    text = err.read_text()
    assert "restarting world (restart 1)" in text and "world failed permanently" in text, text[-3000:]


def test_a_process_that_refuses_its_configuration_is_not_restarted_and_up_exits_2(tmp_path):
    """--resume with an agent checkpoint of another scenario: the agent exits 2 naming the field, the supervisor
    does not restart it, shows its last log line and stops the mission with exit 2."""
    ckpt = tmp_path / "out" / "checkpoints" / "uav-2.ckpt.json"
    stop_up_after(tmp_path, ckpt, 5, "--clock", "lockstep", "--steps", "100000", "--no-record",
                  "--set", "run.checkpoint_every=5")
    data = json.loads(ckpt.read_text())
    data["scenario_toml"] = data["scenario_toml"].replace("alpha = 0.75", "alpha = 0.5")
    data["fingerprint"] = "0123456789abcdef"
    ckpt.write_text(json.dumps(data))
    proc, err = start_up(tmp_path, "--clock", "lockstep", "--steps", "100000", "--no-record",
                         "--set", "run.checkpoint_every=5", "--resume")
    try:
        assert proc.wait(60) == 2, err.read_text()[-3000:]
    finally:
        reap(proc)
    text = err.read_text()
    assert "restarting agent-2" not in text
    assert "agent-2 refused to run (exit 2)" in text, text[-3000:]
    assert "uav-2.ckpt.json: does not fit this mission: scenario learning.alpha 0.75 here, 0.5 in the checkpoint" \
        in " ".join(text.split()), text[-3000:]


def test_agent_without_a_router_says_so_and_retries(tmp_path):
    from tests.support.cluster import free_endpoint
    log = tmp_path / "agent.log"
    proc = subprocess.Popen([*PRL, "agent", "--uav", "1", "--connect", free_endpoint()], stdout=open(log, "wb"),
                            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    try:
        wait_until(lambda: "cannot reach the router" in log.read_text() and "(2/" in log.read_text(), 30,
                   "two connection attempts reported", proc, log)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(15) == 1      # a runtime failure, not bad input: a supervisor would restart it
    finally:
        reap(proc)
