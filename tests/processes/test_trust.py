"""Runs you can trust: a fresh mission never resumes stale state, `--resume` continues one, a process of another
scenario refuses to join, nothing outlives a SIGKILLed supervisor, the test phase reports the epsilon it acts with,
and a recorder behind at the end is let finish (or its loss is reported, never silently)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time

from tests.support.cluster import PRL, checkpoint_step, cluster, pids, reap, start_up, stop_up_after, wait_until

LOCKSTEP = ["--clock", "lockstep", "--set", "run.checkpoint_every=10", "--set", "run.test_steps=20"]


def test_a_reused_folder_is_refused_and_resume_continues_the_mission_exactly(tmp_path, paper):
    """A lockstep mission stopped with Ctrl-C and resumed equals, bit for bit, the in-process run of the whole
    mission: the world and every agent stop at the same cycle boundary and checkpoint everything the next cycle
    needs (generators, pending decisions, exact reward sums)."""
    steps, mission = 400, [*LOCKSTEP, "--steps", "400", "--no-record"]
    stop_up_after(tmp_path, tmp_path / "out" / "checkpoints" / "uav-1.ckpt.json", 100, *mission)
    stopped_at = json.loads((tmp_path / "out" / "checkpoints" / "world.ckpt.json").read_text())["next_step"]
    assert 100 <= stopped_at < steps, stopped_at
    for k in (1, 2, 3):
        assert checkpoint_step(tmp_path / "out" / "checkpoints" / f"uav-{k}.ckpt.json") == stopped_at

    again = subprocess.run([*PRL, "up", "--out", str(tmp_path / "out"), *mission], capture_output=True, text=True,
                           timeout=60)
    assert again.returncode == 2, again.stderr
    message = " ".join(again.stderr.split())
    assert "already holds a mission" in message and "uav-1.ckpt.json" in message and "--resume" in message, message

    other = subprocess.run([*PRL, "up", "--out", str(tmp_path / "out"), *mission, "--resume", "--set",
                            "learning.alpha=0.5"], capture_output=True, text=True, timeout=60)
    assert other.returncode == 2 and "learning.alpha 0.5 here, 0.75 in mission.json" in other.stderr, other.stderr

    proc, err = start_up(tmp_path, *mission, "--resume")
    try:
        assert proc.wait(120) == 0, err.read_text()[-3000:]
    finally:
        reap(proc)
    logs = tmp_path / "out" / "logs"
    for name in ("world", "agent-1", "agent-2", "agent-3"):
        resumed = re.search(r"resumed from .* at cycle (\d+)", (logs / f"{name}.restart1.log").read_text())
        assert resumed and int(resumed.group(1)) == stopped_at, name     # the first session's log is kept too
        assert (logs / f"{name}.log").is_file()
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    result = json.loads((tmp_path / "out" / "world-result.json").read_text())
    assert summary["train_steps"] == steps and result["reward_cycles"] == {"train": steps, "test": 20}

    from prl.experiments.train import run_train
    scenario = paper.replace(**{"run.clock": "lockstep", "run.train_steps": steps, "run.test_steps": 20,
                                "run.checkpoint_every": 10})
    reference = run_train(scenario, tmp_path / "in-process")
    assert summary["q"] == reference["q"]                       # bit for bit, across the stop
    assert summary["avg_reward_train"] == reference["avg_reward_train"]
    assert summary["avg_reward_test"] == reference["avg_reward_test"]


def test_an_agent_of_another_scenario_refuses_to_join_naming_the_field(tmp_path):
    run = ["--run", "t1"]
    with cluster(tmp_path) as c:
        c.router()
        world = c.start("world", "world", *run, "--connect", c.endpoint, "--clock", "lockstep")
        started = time.monotonic()
        agent = c.start("agent-1", "agent", *run, "--connect", c.endpoint, "--clock", "lockstep", "--uav", "1",
                        "--set", "learning.alpha=0.5")
        assert c.wait(agent, 20) == 2
        refused_after = time.monotonic() - started
        recorder = c.start("recorder", "record", *run, "--connect", c.endpoint, "--out", str(tmp_path),
                           "--set", "world.flee_distance=0.4")
        assert c.wait(recorder, 20) == 2
        assert world.poll() is None        # the world goes on waiting for agents of its own scenario
    log = " ".join(c.log("agent-1").split())
    assert "agent 1: does not run the scenario of the world: learning.alpha 0.5 here, 0.75 in the world" in log, log
    assert "world.flee_distance 0.4 here, 0.3 in the world" in " ".join(c.log("recorder").split())
    assert refused_after < 10, refused_after
    print(f"\nMISMATCH agent refused in {refused_after:.2f} s")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_no_child_outlives_a_sigkilled_supervisor_and_the_recording_is_complete(tmp_path):
    proc, err = start_up(tmp_path, "--clock", "async", "--steps", "100000", "--set", "run.time_scale=50")
    names = ("router", "recorder", "world", "agent-1", "agent-2", "agent-3")
    try:
        wait_until(lambda: checkpoint_step(tmp_path / "out" / "checkpoints" / "uav-1.ckpt.json") >= 100
                   and all(pids(err, n) for n in names), 60, "every process running, agent 1 past cycle 100",
                   proc, err)
        children = {n: pids(err, n)[-1] for n in names}
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(5)
        killed = time.monotonic()
        deadline = killed + 5
        while time.monotonic() < deadline and any(_alive(p) for p in children.values()):
            time.sleep(0.05)
        gone_after = time.monotonic() - killed
    finally:
        reap(proc)
        left = {n: p for n, p in children.items() if _alive(p)}
        for p in left.values():
            os.kill(p, signal.SIGKILL)
    assert not left, f"still running 5 s after the supervisor was killed: {left}"
    files = list((tmp_path / "out").glob("*.mcap"))
    inspected = subprocess.run([*PRL, "inspect", str(files[0]), "--json"], capture_output=True, text=True, timeout=60)
    info = json.loads(inspected.stdout)
    assert info["complete"] and info["counts"], info["stopped_by"]
    assert checkpoint_step(tmp_path / "out" / "checkpoints" / "uav-1.ckpt.json") >= 100
    print(f"\nSIGKILL supervisor: every child gone after {gone_after:.2f} s, recording complete")


def test_the_test_phase_records_the_epsilon_it_acts_with(tmp_path):
    from prl.recording.reading import read_mcap

    proc, err = start_up(tmp_path, *LOCKSTEP, "--steps", "60")
    try:
        assert proc.wait(90) == 0, err.read_text()[-3000:]
    finally:
        reap(proc)
    contents = read_mcap(next((tmp_path / "out").glob("*.mcap")))
    plots = [json.loads(m.data) for m in contents.by_topic()["/plot/uav/1"]]
    train = [p["epsilon"] for p in plots if p["mode"] == "train"]
    test = [p["epsilon"] for p in plots if p["mode"] == "test"]
    assert len(train) == 60 and len(test) == 20
    assert train[-1] < 1 and min(train) > 0
    assert test == [0.0] * 20


def test_a_recorder_behind_at_the_end_is_let_finish_and_loses_nothing(tmp_path):
    """A recorder slowed to 1 ms per message (slower than the lockstep mission) still holds a backlog when the
    mission ends: the supervisor shows its progress and waits, and the file is complete with nothing lost."""
    env = {**os.environ, "PRL_RECORD_DELAY_S": "0.001"}
    err = tmp_path / "up.err"
    proc = subprocess.Popen([*PRL, "up", "--out", str(tmp_path / "out"), *LOCKSTEP, "--steps", "400"],
                            stdout=open(tmp_path / "up.out", "wb"), stderr=open(err, "wb"), env=env)
    try:
        assert proc.wait(180) == 0, err.read_text()[-3000:]
    finally:
        reap(proc)
    text = err.read_text()
    assert "recorder finishing its file" in text and "KILLED" not in text, text[-3000:]
    from prl.recording.inspect import inspect_dict
    from prl.recording.reading import Recording
    info = inspect_dict(Recording(next((tmp_path / "out").glob("*.mcap"))))
    assert info["complete"] and not info["gaps"]
    assert all(row["reported"] == row["recorded"] for row in info["counts"].values()), info["counts"]


def test_a_stalled_recorder_is_killed_its_file_recovered_and_the_loss_reported(tmp_path):
    proc, err = start_up(tmp_path, *LOCKSTEP, "--steps", "300")
    try:
        wait_until(lambda: pids(err, "recorder") and checkpoint_step(
            tmp_path / "out" / "checkpoints" / "uav-1.ckpt.json") >= 10, 60, "the mission running", proc, err)
        os.kill(pids(err, "recorder")[-1], signal.SIGSTOP)      # hung: it will never finish its file
        assert proc.wait(120) == 1, err.read_text()[-3000:]
    finally:
        reap(proc)
    text = " ".join(err.read_text().split())
    assert "recorder: KILLED" in text and "recovered" in text, text[-3000:]
    assert "the recording is incomplete:" in text and "are missing" in text and "prl/" in text, text[-3000:]
    recovered = list((tmp_path / "out").glob("*.recovered.mcap"))
    assert len(recovered) == 1
    from prl.recording.reading import read_mcap
    assert read_mcap(recovered[0]).complete
