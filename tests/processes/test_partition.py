"""A cut link between two "machines" (network namespaces A and B joined by one veth pair): the world, its router
and the recorder in A (`prl up --no-agents`), the agents in B behind their own router linked to A's
(`prl up --agents 1-3 --no-world --link`). Mid-mission, B's end of the link goes down for a few seconds.

- lockstep and async: the routers link again, the agents rejoin within a few seconds, the mission runs to its
  end, and A's summary names each UAV's loss (from, to, seconds) and says the result is incomplete (exit 3);
- lockstep, with the world running on to its end during the cut: B's agents hear nothing from it for
  `run.world_silence_s`, say so and exit 5, and B's `prl up` ends with exit 3 instead of hanging.

Only addresses inside the namespaces the test creates (10.213.7.0/30 and each namespace's own 127.0.0.1).
"""

from __future__ import annotations

import json
import time

import pytest

from tests.support.cluster import world_cycle
from tests.support.netns import addr, check_ip, make_hosts

PORT = 7447
LINK = ("a", "va", "10.213.7.1/30", "b", "vb", "10.213.7.2/30")
A = addr(LINK[2])
CUT_S = 4.0
# short waits, so the test is quick: 2 s lockstep timeouts, an 8 s rejoin wait, 15 s of world silence
QUICK = {"run.lockstep_timeout_s": 2, "run.rejoin_wait_s": 8, "run.world_silence_s": 15, "run.checkpoint_every": 50}


@pytest.fixture
def hosts(tmp_path):
    yield from make_hosts(tmp_path, ("a", "b"), [LINK])


def start_mission(hosts, tmp_path, clock: str, steps: int, test_steps: int, **fields: float):
    sets = [a for field, value in {**QUICK, **fields}.items() for a in ("--set", f"{field}={value}")]
    common = ["paper", "--run", "part", "--clock", clock, "--steps", str(steps), "--set",
              f"run.test_steps={test_steps}", *sets]
    world = hosts.start("a", "up-a", "up", *common, "--listen", f"tcp/{A}:{PORT}", "--no-agents",
                        "--out", str(tmp_path / "a"))
    time.sleep(1.0)
    agents = hosts.start("b", "up-b", "up", *common, "--agents", "1-3", "--no-world", "--listen",
                         f"tcp/127.0.0.1:{PORT}", "--link", f"tcp/{A}:{PORT}", "--out", str(tmp_path / "b"))
    return world, agents


def wait_for_cycle(hosts, tmp_path, cycle: int, timeout_s: float) -> None:
    """Until the world has checkpointed `cycle` (its file says where it is)."""
    path = tmp_path / "a" / "checkpoints" / "world.ckpt.json"
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if world_cycle(path) >= cycle:
            return
        time.sleep(0.1)
    raise AssertionError(f"the world did not reach cycle {cycle}:\n{hosts.tail('up-a')}\n{hosts.tail('up-b')}")


def cut(hosts, seconds: float) -> None:
    check_ip("-n", hosts.ns("b"), "link", "set", "vb", "down")
    time.sleep(seconds)
    check_ip("-n", hosts.ns("b"), "link", "set", "vb", "up")


@pytest.mark.parametrize("clock, steps", [("lockstep", 600), ("async", 800)])
def test_a_healed_partition_rejoins_and_the_summary_says_what_was_lost(hosts, tmp_path, clock, steps):
    world, agents = start_mission(hosts, tmp_path, clock, steps, 100)
    wait_for_cycle(hosts, tmp_path, 150, 90)
    cut(hosts, CUT_S)
    assert hosts.wait(world, 150) == 3, f"A: expected exit 3 (incomplete):\n{hosts.tail('up-a')}"
    assert hosts.wait(agents, 60) == 0, f"B:\n{hosts.tail('up-b')}"

    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["complete"] is False and summary["incomplete"], summary
    assert set(summary["q"]) == {"1", "2", "3"}, "every UAV's final q-values, after the rejoin"
    for k in ("1", "2", "3"):
        row = summary["uavs"][k]
        assert row["of"] == steps + 100 and len(row["lost"]) == 1, row
        episode = row["lost"][0]
        assert episode["to_cycle"] is not None, f"UAV {k} never rejoined: {row}"
        assert CUT_S - 2 <= episode["seconds"] <= CUT_S + 6, f"UAV {k}: back only after {episode['seconds']} s"
        if clock == "lockstep":   # the world waited for them: only the cycles in flight were lost
            assert row["decided"] >= row["of"] - 3, row
    assert "mission INCOMPLETE" in hosts.log("up-a")
    if clock == "lockstep":
        assert "waiting up to 8 s for lost agents" in (tmp_path / "a" / "logs" / "world.log").read_text()


def test_agents_cut_off_from_a_world_that_finished_say_so_and_end(hosts, tmp_path):
    world, agents = start_mission(hosts, tmp_path, "lockstep", 600, 100,
                                  **{"run.rejoin_wait_s": 0, "run.world_silence_s": 6})
    wait_for_cycle(hosts, tmp_path, 100, 90)
    check_ip("-n", hosts.ns("b"), "link", "set", "vb", "down")
    try:
        assert hosts.wait(world, 60) == 3, f"A: expected exit 3 (incomplete):\n{hosts.tail('up-a')}"
    finally:
        check_ip("-n", hosts.ns("b"), "link", "set", "vb", "up")
    cut_at = time.monotonic()
    assert hosts.wait(agents, 40) == 3, f"B: expected exit 3:\n{hosts.tail('up-b')}"
    assert time.monotonic() - cut_at < 40
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["complete"] is False
    assert all(summary["uavs"][k]["lost"][-1]["to_cycle"] is None for k in ("1", "2", "3")), summary["uavs"]
    b_log = hosts.log("up-b")
    assert "heard nothing from its world" in b_log and "INCOMPLETE" in b_log, b_log[-2000:]
    for k in (1, 2, 3):
        assert "heard nothing from the world" in (tmp_path / "b" / "logs" / f"agent-{k}.log").read_text()
    b_summary = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert b_summary["complete"] is False and any("heard nothing" in r for r in b_summary["incomplete"])
