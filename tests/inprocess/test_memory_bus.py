"""The world's and the agents' clocks without a router: the real WorldNode and AgentNodes, each on its own
MemoryTransport of one MemoryHub, in threads of this process. A lockstep mission equals the in-process runner bit
for bit; a silent agent is held still; a late joiner joins; a stopped and restarted world carries on exactly;
the async world never runs ahead of its clock."""

from __future__ import annotations

import json
import logging
import threading
import time

import pytest

from agent.checkpoint import load_checkpoint
from agent.node import load_resumes, run_host
from common import keys
from common.messages import Limits, WorldState
from common.node import Node
from common.rng import make_rng
from common.transport import MemoryHub, MemoryTransport, matches
from world.node import read_world_checkpoint, run_world, world_node

RUN = "mem"


def listener(hub, scenario, k):
    """A plain listener on the hub, publishing as agent k with its link model (what an agent's node would be)."""
    return Node(MemoryTransport(hub), RUN, "agent", k, Limits.of(scenario), scenario.link,
                make_rng(scenario.run.seed, "link", k))


class Mission:
    """A world and agents on one MemoryHub, each in a thread with its own stop event."""

    def __init__(self, scenario, labels, folder):
        self.scenario, self.labels, self.folder = scenario, labels, folder
        self.hub = MemoryHub()
        self.threads: dict[str, tuple[threading.Thread, threading.Event]] = {}
        self.records: list[logging.LogRecord] = []
        handler = logging.Handler()
        handler.emit = self.records.append
        self.log = logging.getLogger(f"test.membus.{id(self)}")
        self.log.addHandler(handler)
        self.log.setLevel(logging.INFO)

    def _start(self, name, body):
        stop = threading.Event()
        thread = threading.Thread(target=body, args=(stop,), name=name, daemon=True)
        self.threads[name] = (thread, stop)
        thread.start()

    def world(self, resume=None):
        ckpt = self.folder / "world.ckpt.json"

        def body(stop):
            with world_node(MemoryTransport(self.hub), self.scenario, RUN) as node:
                run_world(self.scenario, node, stop, self.log, self.folder, ckpt, resume)
        self._start("world", body)

    def agent(self, *uavs):
        """One agent process hosting `uavs` (one UAV: a lone agent)."""
        ckpts = {k: self.folder / f"uav-{k}.ckpt.json" for k in uavs}

        def body(stop):
            resumes, _ = load_resumes(self.scenario, RUN, ckpts, self.log)
            run_host(self.scenario, MemoryTransport(self.hub), RUN, list(uavs), self.labels, ckpts, resumes, stop,
                     self.log)
        self._start(keys.identity_of(list(uavs)), body)

    def stop(self, name, timeout_s=30):
        thread, stop = self.threads[name]
        stop.set()
        self.join(name, timeout_s)

    def join(self, name, timeout_s=60):
        thread, _ = self.threads[name]
        thread.join(timeout_s)
        assert not thread.is_alive(), f"{name} still running after {timeout_s} s"

    def close(self):
        for name, (thread, stop) in self.threads.items():
            stop.set()
        for thread, _ in self.threads.values():
            thread.join(10)

    def logged(self, text):
        return any(text in r.getMessage() for r in self.records)

    def result(self):
        return json.loads((self.folder / "world-result.json").read_text())


@pytest.fixture
def mission(tmp_path, paper, labels):
    missions = []

    def make(**overrides):
        m = Mission(paper.replace(**{"run.clock": "lockstep", "run.test_steps": 10, "run.checkpoint_every": 10,
                                     **overrides}), labels, tmp_path)
        missions.append(m)
        return m
    yield make
    for m in missions:
        m.close()


def test_key_expressions_match_as_zenohs_do():
    assert matches("prl/r/uav/*/cmd", "prl/r/uav/2/cmd") and not matches("prl/r/uav/*/cmd", "prl/r/uav/2/beacon")
    assert matches("prl/r/**", "prl/r/stats/agent/1") and matches("prl/r/**", "prl/r")
    assert not matches("prl/r/*", "prl/r/world/state")


def reference(scenario, labels, steps):
    import tempfile
    from pathlib import Path

    from prl.experiments.train import run_train
    with tempfile.TemporaryDirectory() as d:
        return run_train(scenario.replace(**{"run.train_steps": steps}), Path(d))


def test_a_lockstep_mission_without_a_router_equals_the_in_process_runner(mission, labels):
    m = mission(**{"run.train_steps": 200})
    m.world()
    for k in (1, 2, 3):
        m.agent(k)
    m.join("world")
    for k in (1, 2, 3):
        m.join(f"agent-{k}")
    ref = reference(m.scenario, labels, 200)
    assert m.result()["avg_reward_train"] == ref["avg_reward_train"]
    assert m.result()["avg_reward_test"] == ref["avg_reward_test"]
    for k in (1, 2, 3):
        ckpt = load_checkpoint(m.folder / f"uav-{k}.ckpt.json")
        assert list(ckpt.q_motion) == ref["q"][str(k)]["motion"] and list(ckpt.q_sensor) == ref["q"][str(k)]["sensor"]


def test_a_silent_agent_is_held_still_and_the_mission_goes_on(mission):
    m = mission(**{"run.train_steps": 15, "run.lockstep_timeout_s": 0.05})
    states = []
    watcher = listener(m.hub, m.scenario, 9)   # a plain listener of the world's states
    watcher.subscribe(keys.world_state(RUN), WorldState)
    silent = listener(m.hub, m.scenario, 3)
    silent.declare_token(keys.host_alive(RUN, 3))       # a process carrying UAV 3, alive, that never answers
    silent.announce()
    m.world()
    m.agent(1)
    m.agent(2)
    m.join("world")
    while (item := watcher.next(0.0)) is not None:
        states.append(item.message)
    silent.close()
    watcher.close()
    assert m.logged("no command from agents [3]")
    assert m.result()["steps"] == 25
    train = [s for s in states if s.mode == "train"]
    moved = [s.step for a, s in zip(train, train[1:]) if s.episode == a.episode and (s.uav_pos[2] != a.uav_pos[2]).any()]
    assert not moved, f"UAV 3 moved at cycles {moved}"
    assert all(load_checkpoint(m.folder / f"uav-{k}.ckpt.json").step == 15 for k in (1, 2))


def test_a_late_agent_joins_from_a_later_cycle(mission):
    m = mission(**{"run.train_steps": 200, "run.start_timeout_s": 1.0})
    m.world()
    m.agent(1)
    m.agent(2)
    deadline = time.monotonic() + 30
    first = m.folder / "uav-1.ckpt.json"          # written after cycle 10: the mission is under way without 3
    while not (m.logged("starting without agents [3]") and first.is_file()) and time.monotonic() < deadline:
        time.sleep(0.01)
    m.agent(3)
    m.join("world")
    for k in (1, 2, 3):
        m.join(f"agent-{k}")
    late = load_checkpoint(m.folder / "uav-3.ckpt.json").step
    assert 0 < late < load_checkpoint(m.folder / "uav-1.ckpt.json").step == 200


def test_a_stopped_world_restarted_from_its_checkpoint_carries_on_exactly(mission, labels):
    m = mission(**{"run.train_steps": 300})
    m.world()
    for k in (1, 2, 3):
        m.agent(k)
    ckpt = m.folder / "world.ckpt.json"
    deadline = time.monotonic() + 30
    while not (ckpt.is_file() and json.loads(ckpt.read_text())["next_step"] >= 50) and time.monotonic() < deadline:
        time.sleep(0.01)
    m.stop("world")
    stopped_at = json.loads(ckpt.read_text())["next_step"]
    assert 50 <= stopped_at < 300
    m.world(read_world_checkpoint(ckpt, m.scenario, RUN))
    m.join("world")
    for k in (1, 2, 3):
        m.join(f"agent-{k}")
    assert m.logged(f"resumed from {ckpt} at cycle {stopped_at}")
    ref = reference(m.scenario, labels, 300)
    assert (m.result()["avg_reward_train"], m.result()["avg_reward_test"]) == (ref["avg_reward_train"],
                                                                                ref["avg_reward_test"])
    assert list(load_checkpoint(m.folder / "uav-2.ckpt.json").q_motion) == ref["q"]["2"]["motion"]


def test_the_async_world_never_runs_ahead_of_its_clock(mission):
    m = mission(**{"run.clock": "async", "run.train_steps": 40, "run.test_steps": 0, "run.time_scale": 120.0})
    period = m.scenario.world.step_s / m.scenario.run.time_scale      # 10 ms
    for k in (1, 2, 3):
        m.agent(k)
    m.world()
    m.join("world")
    result = m.result()
    assert result["steps"] == 40 and result["mission_wall_s"] >= 0.95 * 40 * period
    assert set(result["async_decisions_per_s"]) == {"1", "2", "3"}


@pytest.mark.parametrize("team, hosts, steps", [
    ("team10", ["1-5", "6-10"], 40), ("team10", ["1-3", "4-10"], 40), ("team10", ["1,4,7-9", "2-3,5-6,10"], 40),
    ("team30", ["1-10", "11-20", "21-30"], 40), ("team300", ["1-150", "151-300"], 10),
    ("paper-peers", ["1", "2-3"], 60)])
def test_agent_hosts_equal_the_in_process_runner_bit_for_bit(tmp_path, team, hosts, steps):
    """Hosts of many UAVs (even and uneven splits), their traffic in bundles: positions and world rewards every
    cycle, every UAV's own reward and final q-values, and the mission's averages are those of the in-process runner
    (which lone agents equal, above): being in one process gives a UAV nothing its own messages do not."""
    from agent.labels import load_labels
    from common.config import load_scenario
    from common.messages import LearningBundle
    from tests.support.equality import assert_equals_runner

    test_steps = steps // 5
    scenario = load_scenario(team, {"run.clock": "lockstep", "run.train_steps": steps, "run.test_steps": test_steps,
                                    "run.checkpoint_every": steps // 2})
    labels = load_labels(scenario)
    m = Mission(scenario, labels, tmp_path)
    try:
        watcher = listener(m.hub, scenario, 1)   # a plain listener
        watcher.subscribe(keys.world_state(RUN), WorldState)
        watcher.subscribe(keys.all_uavs(RUN, "learning"), LearningBundle)
        m.world()
        groups = [keys.parse_uav_ids(spec, scenario.world.n_uavs) for spec in hosts]   # as `prl agent --uav` reads
        for uavs in groups:
            m.agent(*uavs)
        m.join("world", 120)
        for uavs in groups:
            m.join(keys.identity_of(uavs))
        received = []
        while (item := watcher.next(0.0)) is not None:
            received.append(item)
        watcher.close()
    finally:
        m.close()
    states = {i.message.step: i.message for i in received if isinstance(i.message, WorldState)}
    own = {(row.uav, i.message.step): row.reward for i in received if isinstance(i.message, LearningBundle)
           for row in i.message.rows}
    assert_equals_runner(scenario, states, tmp_path, tmp_path / "world-result.json")
    n = scenario.world.n_uavs
    assert len(own) == n * (steps + test_steps)
    assert all(r == states[t].rewards[k - 1] for (k, t), r in own.items()), "a UAV's own reward is not the world's"


def test_an_async_host_under_a_lossy_delayed_link_decides_for_every_uav(tmp_path):
    """Hosts of 5 in async under 20 % loss, 20 % more on beacons and 5 +- 2 ms delay: every hosted UAV gets its own
    losses (its own link model, counted in its own stats) and keeps deciding, beacons arriving late through its own
    delay line."""
    from agent.labels import load_labels
    from common.config import load_scenario
    from common.messages import LearningBundle, NodeStats

    scenario = load_scenario("team10", {"run.clock": "async", "run.train_steps": 60, "run.test_steps": 0,
                                        "run.time_scale": 60.0, "link.loss": 0.2, "link.beacon_loss": 0.2,
                                        "link.delay_s": 0.005, "link.jitter_s": 0.002})
    m = Mission(scenario, load_labels(scenario), tmp_path)
    try:
        watcher = listener(m.hub, load_scenario("team10"), 1)     # an unimpaired listener
        watcher.subscribe(keys.all_uavs(RUN, "learning"), LearningBundle)
        watcher.subscribe(keys.all_stats(RUN), NodeStats)
        m.world()
        m.agent(1, 2, 3, 4, 5)
        m.agent(6, 7, 8, 9, 10)
        m.join("world", 60)
        m.join("host-1-5")
        m.join("host-6-10")
        received = []
        while (item := watcher.next(0.0)) is not None:
            received.append(item.message)
        watcher.close()
    finally:
        m.close()
    learned = {row.uav for msg in received if isinstance(msg, LearningBundle) for row in msg.rows}
    lost: dict[str, int] = {}
    for msg in received:
        for row in msg.uavs if isinstance(msg, NodeStats) else ():
            lost[f"agent-{row.uav}"] = max(lost.get(f"agent-{row.uav}", 0), row.link_lost)
    assert learned == set(range(1, 11))
    assert all(lost.get(f"agent-{k}", 0) > 0 for k in range(1, 11)), lost
    assert len(set(lost.values())) > 1, f"every UAV lost the same count, as if they shared one link: {lost}"


def test_the_extended_learner_flies_async_and_learns_from_its_peers_announcements(tmp_path):
    """paper-peers in the async clock: lone agents decide on whatever beacons arrived, every cycle is played and
    learned from, and the checkpoints carry the announcements heard by target (0..2 each)."""
    from agent.labels import load_labels
    from common.config import load_scenario

    scenario = load_scenario("paper-peers", {"run.clock": "async", "run.train_steps": 60, "run.test_steps": 10,
                                             "run.time_scale": 60.0, "run.checkpoint_every": 20})
    m = Mission(scenario, load_labels(scenario), tmp_path)
    try:
        for k in (1, 2, 3):
            m.agent(k)
        m.world()
        m.join("world", 120)
        for k in (1, 2, 3):
            m.join(f"agent-{k}")
    finally:
        m.close()
    result = m.result()
    assert result["complete"] and result["steps"] == 70
    for k in (1, 2, 3):
        ckpt = load_checkpoint(tmp_path / f"uav-{k}.ckpt.json")
        assert len(ckpt.announced) == scenario.world.n_targets and set(ckpt.announced) <= {0, 1, 2}
        assert any(q != 0 for q in ckpt.q_sensor)
