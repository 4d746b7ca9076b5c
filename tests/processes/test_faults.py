"""Fault injection under `prl up`: SIGKILL of the world, the router and the recorder, and SIGSTOP of an agent
past its liveliness lease. Each test measures the time to recover and checks that the mission completes."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time

from tests.support.cluster import PRL, assert_lost_and_back, checkpoint_step, pids, reap, start_up, wait_until, world_cycle

ASYNC = ["--clock", "async", "--set", "run.time_scale=60", "--set", "run.test_steps=30", "--set",
         "run.checkpoint_every=10"]


def report(tmp_path, fault: str, recovery_s: float) -> None:
    """Print the fault's figures: recovery time, and messages lost per the recordings' sequence numbers."""
    from prl.recording.reading import read_mcap
    missing = gaps = 0
    for f in (tmp_path / "out").glob("*.mcap"):
        for row in (json.loads(v) for v in read_mcap(f).metadata_named("prl.counts").values()):
            gaps += sum(b - a + 1 for a, b in row["gaps"])
            missing += max(0, (row["reported"] or 0) - row["recorded"])
    print(f"\nFAULT {fault}: recovered in {recovery_s:.2f} s; recorder: {gaps} messages missing in sequence gaps, "
          f"{missing} fewer recorded than reported")


def restarted_at(err, name: str, after: float, proc, timeout_s: float = 20) -> float:
    """Seconds from `after` until the supervisor reports restarting `name`."""
    wait_until(lambda: f"restarting {name}" in err.read_text(), timeout_s, f"{name} restarted", proc, err)
    return time.monotonic() - after


def test_killed_world_resumes_from_its_checkpoint(tmp_path):
    proc, err = start_up(tmp_path, *ASYNC, "--steps", "400")
    ckpt = tmp_path / "out" / "checkpoints" / "world.ckpt.json"
    try:
        wait_until(lambda: ckpt.is_file() and pids(err, "world"), 60, "a world checkpoint", proc, err)
        wait_until(lambda: world_cycle(ckpt) >= 60, 60, "world past cycle 60", proc, err)
        killed = time.monotonic()
        os.kill(pids(err, "world")[-1], signal.SIGKILL)
        recovery = restarted_at(err, "world", killed, proc)
        assert recovery < 2.0, recovery
        assert proc.wait(120) == 0, err.read_text()[-3000:]
    finally:
        reap(proc)
    assert "resumed" not in (tmp_path / "out" / "logs" / "world.log").read_text()   # its first start
    log = (tmp_path / "out" / "logs" / "world.restart1.log").read_text()                # a log of its own
    resumed = re.search(r"resumed from .* at cycle (\d+)", log)
    assert resumed and int(resumed.group(1)) >= 60, log[-2000:]
    assert "restarting agent" not in err.read_text()          # no agent crashed
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["train_steps"] == 400
    report(tmp_path, "SIGKILL world", recovery)


def test_killed_router_comes_back_and_nodes_reconnect(tmp_path):
    proc, err = start_up(tmp_path, *ASYNC, "--steps", "400")
    ckpt = tmp_path / "out" / "checkpoints" / "uav-1.ckpt.json"
    try:
        wait_until(lambda: checkpoint_step(ckpt) >= 30 and pids(err, "router"), 60, "agent 1 past cycle 30",
                   proc, err)
        killed = time.monotonic()
        os.kill(pids(err, "router")[-1], signal.SIGKILL)
        recovery = restarted_at(err, "router", killed, proc)
        step_at_kill = checkpoint_step(ckpt)
        wait_until(lambda: checkpoint_step(ckpt) > step_at_kill + 20, 60, "agents learning again", proc, err)
        assert proc.wait(120) == 3, err.read_text()[-3000:]   # incomplete: the summary says what was lost
    finally:
        reap(proc)
    assert recovery < 2.0, recovery
    assert not re.search(r"restarting (world|agent)", err.read_text())   # the nodes reconnected by themselves
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert_lost_and_back(summary, {1, 2, 3}, 3)         # every agent lost its router for a while
    report(tmp_path, "SIGKILL router", recovery)


def test_killed_recorder_restarts_into_a_new_file_and_the_old_one_is_recoverable(tmp_path):
    proc, err = start_up(tmp_path, *ASYNC, "--steps", "400")
    try:
        wait_until(lambda: pids(err, "recorder") and checkpoint_step(tmp_path / "out" / "checkpoints" /
                                                                    "uav-1.ckpt.json") >= 40, 60, "recording", proc, err)
        time.sleep(1)
        killed = time.monotonic()
        os.kill(pids(err, "recorder")[-1], signal.SIGKILL)
        recovery = restarted_at(err, "recorder", killed, proc)
        assert proc.wait(120) == 3, err.read_text()[-3000:]   # incomplete: the summary says what was lost
    finally:
        reap(proc)
    assert recovery < 2.0, recovery
    files = sorted((f for f in (tmp_path / "out").glob("*.mcap") if not f.name.endswith(".recovered.mcap")),
                   key=lambda p: p.stat().st_mtime)
    assert len(files) == 2, files
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["complete"] is False and summary["recording"]["missing"], summary      # the loss is told
    assert all(row["lost"] == [] for row in summary["uavs"].values())                      # the team was whole
    out = subprocess.run([*PRL, "inspect", str(tmp_path / "out"), "--json"], capture_output=True, text=True,
                         timeout=120)
    infos = {i["file"]: i for i in json.loads(out.stdout)}
    recovered = files[0].with_name(files[0].stem + ".recovered.mcap")     # prl up recovered it at the end
    assert set(infos) == {str(recovered), str(files[1])}        # a folder's damaged file is shown by its copy
    assert infos[str(files[1])]["complete"] and infos[str(recovered)]["complete"]
    assert infos[str(recovered)]["messages"] > 0
    fixed = subprocess.run([*PRL, "recover", str(files[0])], capture_output=True, text=True, timeout=120)
    assert fixed.returncode == 0 and "verified" in fixed.stdout
    report(tmp_path, "SIGKILL recorder", recovery)


def test_stopped_agent_is_reported_lost_and_rejoins_after_sigcont(tmp_path):
    proc, err = start_up(tmp_path, "--clock", "lockstep", "--steps", "400", "--set", "run.test_steps=10",
                         "--set", "run.checkpoint_every=10")
    world_log = tmp_path / "out" / "logs" / "world.log"
    try:
        wait_until(lambda: checkpoint_step(tmp_path / "out" / "checkpoints" / "uav-2.ckpt.json") >= 50
                   and pids(err, "agent-2"), 60, "agent 2 past cycle 50", proc, err)
        pid = pids(err, "agent-2")[-1]
        stopped = time.monotonic()
        os.kill(pid, signal.SIGSTOP)
        wait_until(lambda: "agent 2 lost" in world_log.read_text(), 15, "agent 2 reported lost", proc, err)
        lost_after = time.monotonic() - stopped
        time.sleep(1.0)
        os.kill(pid, signal.SIGCONT)
        resumed = time.monotonic()
        wait_until(lambda: world_log.read_text().count("agent 2 is alive") >= 2, 30, "agent 2 back", proc, err)
        rejoin = time.monotonic() - resumed
        assert proc.wait(120) == 3, err.read_text()[-3000:]   # incomplete: the summary says what was lost
    finally:
        reap(proc)
    assert lost_after < 5.0, lost_after            # the liveliness lease is 2 s
    assert rejoin < 10.0, rejoin
    assert "restarting agent-2" not in err.read_text()
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert_lost_and_back(summary, {2}, 3)
    assert any(q != 0 for q in summary["q"]["2"]["motion"])
    report(tmp_path, f"SIGSTOP agent (lost after {lost_after:.2f} s)", rejoin)


def test_killed_lockstep_world_is_restarted_and_the_result_is_unchanged(tmp_path, paper):
    """SIGKILL the world of a lockstep mission: it resumes from its checkpoint, every agent sees it go back to
    that cycle and reloads its own checkpoint of the same cycle, and the mission's result equals, bit for bit,
    the in-process run of the whole mission."""
    steps = 400
    proc, err = start_up(tmp_path, "--clock", "lockstep", "--steps", str(steps), "--set", "run.test_steps=20",
                         "--set", "run.checkpoint_every=10", "--no-record")
    ckpt = tmp_path / "out" / "checkpoints" / "world.ckpt.json"
    try:
        wait_until(lambda: ckpt.is_file() and pids(err, "world"), 60, "a world checkpoint", proc, err)
        wait_until(lambda: world_cycle(ckpt) >= 100, 60, "world past cycle 100", proc, err)
        os.kill(pids(err, "world")[-1], signal.SIGKILL)
        assert proc.wait(120) == 0, err.read_text()[-3000:]
    finally:
        reap(proc)
    logs = tmp_path / "out" / "logs"
    resumed = int(re.search(r"resumed from .* at cycle (\d+)", (logs / "world.restart1.log").read_text()).group(1))
    assert 100 <= resumed < steps
    went_back = 0
    for k in (1, 2, 3):      # killed mid-cycle, it goes back; killed right after a checkpoint, it resumes where they are
        log = (logs / f"agent-{k}.log").read_text()
        assert "no checkpoint of that cycle" not in log, log[-2000:]
        went_back += f"the world went back to cycle {resumed}: reloaded my checkpoint" in log
    from prl.experiments.train import run_train
    scenario = paper.replace(**{"run.clock": "lockstep", "run.train_steps": steps, "run.test_steps": 20,
                                "run.checkpoint_every": 10})
    reference = run_train(scenario, tmp_path / "in-process")
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["q"] == reference["q"]
    assert (summary["avg_reward_train"], summary["avg_reward_test"]) == (reference["avg_reward_train"],
                                                                         reference["avg_reward_test"])
    print(f"\nFAULT SIGKILL lockstep world: resumed at cycle {resumed}, {went_back} agents reloaded that cycle, "
          f"result bit for bit the in-process one")
