"""The distributed runtime on loopback: a router, the world and one process per agent.

Lockstep equals the in-process runner bit for bit; each agent's own reward equals the world's ground
truth; async learns with a slowed agent; a flood of bad messages leaves every node running."""

from __future__ import annotations

import json
import os
import threading
import time

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from common import keys
from common.messages import (
    CommandBundle,
    LearningBundle,
    Limits,
    MessageError,
    NodeStats,
    WorldState,
)
from prl.experiments.runner import RunBatch, evaluate
from tests.support.cluster import PRL, client_session, cluster, mission_args
from tests.support.traffic import collect, flood

RUN = "t1"


def start_team(c, tmp_path, scenario_args, agent_extra=None):
    agent_extra = agent_extra or {}
    world = c.start("world", "world", *mission_args(c, RUN, *scenario_args, "--out", str(tmp_path / "out")))
    agents = {k: c.start(f"agent-{k}", "agent", *mission_args(c, RUN, *scenario_args, "--uav", str(k), "--checkpoint",
                                                                str(tmp_path / f"uav-{k}.json"), *agent_extra.get(k, [])))
              for k in (1, 2, 3)}
    return world, agents


def test_lockstep_equals_in_process_bit_for_bit(tmp_path, paper, labels):
    steps, test_steps, seed, lam = 300, 30, 3, 0.5
    scenario = paper.replace(**{"run.clock": "lockstep", "run.train_steps": steps, "run.test_steps": test_steps,
                                "run.seed": seed, "learning.td_lambda": lam})
    args = ["--set", "run.clock=lockstep", "--set", f"run.test_steps={test_steps}", "--steps", str(steps),
            "--seed", str(seed), "--lambda", str(lam)]
    states, learning, lock = [], [], threading.Lock()
    with cluster(tmp_path) as c:
        c.router()
        with client_session(c.endpoint) as session:
            subs = [collect(session, keys.world_state(RUN), WorldState, Limits.of(scenario), states, lock),
                    collect(session, keys.all_uavs(RUN, "learning"), LearningBundle, Limits.of(scenario), learning,
                            lock)]
            time.sleep(0.3)
            world, agents = start_team(c, tmp_path, args)
            assert c.wait(world, 120) == 0
            for proc in agents.values():
                assert c.wait(proc, 30) == 0
            time.sleep(0.3)
            for sub in subs:
                sub.undeclare()

    team = RunBatch(scenario, labels, [seed], [lam])
    ref_pos, ref_reward = [], []
    for _ in range(steps):
        ref_reward.append(team.cycle()[0].copy())
        ref_pos.append(team.world.state.uav_pos[0].copy())
    ref_test = evaluate(scenario, labels, [seed], team.agents.motion.q, team.agents.sensor.q, test_steps)

    by_step = {m.step: m for _, m in states}
    assert sorted(by_step) == list(range(steps + test_steps)), "one world state per cycle"
    for t in range(steps):
        assert np.array_equal(by_step[t].uav_pos, ref_pos[t]), f"positions differ at cycle {t}"
        assert np.array_equal(by_step[t].rewards, ref_reward[t]), f"ground-truth reward differs at cycle {t}"
    for i in range(test_steps):
        assert np.array_equal(by_step[steps + i].rewards, ref_test[i, 0]), f"test reward differs at test cycle {i}"
    agent_rewards = {(row.uav, m.step): row.reward for _, m in learning for row in m.rows}
    assert len(agent_rewards) == 3 * (steps + test_steps)
    for (k, t), r in agent_rewards.items():
        assert r == by_step[t].rewards[k - 1], f"agent {k}'s own reward differs from the world's at cycle {t}"
    for k in (1, 2, 3):
        ckpt = json.loads((tmp_path / f"uav-{k}.json").read_text())
        assert ckpt["q_motion"] == team.agents.motion.q[k - 1].tolist()
        assert ckpt["q_sensor"] == team.agents.sensor.q[k - 1].tolist()
        assert ckpt["step"] == steps
    from prl.experiments.train import run_train
    reference = run_train(scenario, tmp_path / "in-process")
    result = json.loads((tmp_path / "out" / "world-result.json").read_text())
    assert result["avg_reward_train"] == reference["avg_reward_train"]    # the same bits: both sum exactly
    assert result["avg_reward_test"] == reference["avg_reward_test"]


def test_async_team_learns_with_a_slowed_agent(tmp_path, paper, labels):
    """Agent 3 waits 50 ms before each decision, twice a 24 ms tick; a faster epsilon decay keeps it short.
    1000 cycles: after 700, a few runs in a hundred had not learned yet (in-process, 60 seeds: 3 % below the
    threshold at 700 cycles, none at 1000), and async timing makes each run different. A 400-cycle test averages
    out more of that: four runs on 2026-12-16 scored 7.10-7.55 (2.03-2.16x)."""
    steps, test_steps = 1000, 400
    args = ["--set", "run.clock=async", "--set", "run.time_scale=50", "--set", f"run.test_steps={test_steps}",
            "--steps", str(steps), "--seed", "2", "--set", "learning.epsilon_decay=0.996"]
    with cluster(tmp_path) as c:
        c.router()
        world, agents = start_team(c, tmp_path, args, {3: ["--decision-delay", "0.05"]})
        assert c.wait(world, 120) == 0
        for proc in agents.values():
            assert c.wait(proc, 30) == 0
    result = json.loads((tmp_path / "out" / "world-result.json").read_text())
    before = evaluate(paper, labels, list(range(10)), None, None, 200).mean()
    slow = json.loads((tmp_path / "uav-3.json").read_text())["step"]
    fast = json.loads((tmp_path / "uav-1.json").read_text())["step"]
    assert slow < 0.8 * fast, f"agent 3 was not slowed: {slow} cycles against {fast}"
    assert result["avg_reward_test"] > 1.4 * before, (result, before)


def _rejected(payload: bytes) -> bool:
    from common.messages import MESSAGE_TYPES
    limits = Limits(3, 6, 2.0)
    for cls in MESSAGE_TYPES:
        try:
            cls.decode(payload, limits)
            return False
        except MessageError:
            pass
    return True


junk = st.one_of(st.none(), st.booleans(), st.integers(-2**63, 2**63 - 1), st.floats(), st.text(max_size=20),
                 st.binary(max_size=20), st.lists(st.floats(), max_size=8),
                 st.dictionaries(st.text(max_size=5), st.integers(0, 9), max_size=3))


def _valid_examples() -> list[dict]:
    """One valid message of each type that the nodes subscribe to (as msgpack maps): bundles of one row, as lone
    agents send them and the world sends them sensors."""
    from common.messages import BeaconBundle, SensorsBundle, Status
    head = dict(run=RUN, step=1, seq=1, sim_time=1.2, wall_time=1.0)
    z2 = [1.0, 1.0]
    return [m.to_dict() for m in (
        CommandBundle(**head, sender="agent-1", rows=[{"uav": 1, "phase": "move", "destination": z2, "aim": -1}]),
        BeaconBundle(**head, sender="agent-2", rows=[{"uav": 2, "pos": z2, "aim": 0, "tracked": [0, 3]}]),
        SensorsBundle(**head, sender="world", rows=[{
            "uav": 3, "phase": "move", "mode": "train", "episode": 0, "own_pos": z2, "uav_ids": [0, 1],
            "uav_pos": [z2, z2], "target_ids": list(range(6)), "target_pos": [z2] * 6, "target_values": [0.0] * 6,
            "absent": []}]),
        Status(**head, sender="world", state="running", clock="lockstep", train_steps=1, test_steps=1, fingerprint="0" * 16,
               start_time=1.0, step_s=1.2))]


@st.composite
def structurally_valid_but_wrong(draw):
    """A real message with one field replaced, removed or added; never one that decodes."""
    content = dict(draw(st.sampled_from(_valid_examples())))
    name = draw(st.sampled_from(sorted(content)))
    how = draw(st.sampled_from(["replace", "remove", "add"]))
    if how == "replace":
        content[name] = draw(junk)
    elif how == "remove":
        del content[name]
    else:
        content[draw(st.text(min_size=1, max_size=8).filter(lambda k: k not in content))] = draw(junk)
    return msgpack.packb(content, use_bin_type=True)


@settings(max_examples=1, deadline=None, suppress_health_check=list(HealthCheck), phases=[Phase.generate])
@given(wrong=st.lists(structurally_valid_but_wrong().filter(_rejected), min_size=60, max_size=60))
def test_bad_message_flood_is_dropped_and_counted(tmp_path, paper, labels, wrong):
    steps, test_steps, seed = 400, 10, 4
    scenario = paper.replace(**{"run.clock": "lockstep", "run.train_steps": steps, "run.test_steps": test_steps,
                                "run.seed": seed})
    args = ["--set", "run.clock=lockstep", "--set", f"run.test_steps={test_steps}", "--steps", str(steps),
            "--seed", str(seed)]
    good = _valid_examples()[0]
    from common.messages import Status
    foreign_done = Status(run=RUN, sender="world", step=5, seq=0, sim_time=6.0, wall_time=0.0, state="done",
                          clock="lockstep", train_steps=steps, test_steps=test_steps, start_time=1.0, step_s=1.2,
                          fingerprint="0123456789abcdef").encode()     # valid, but of another scenario
    hostile = [foreign_done, os.urandom(40), b"", msgpack.packb([1, 2, 3]), msgpack.packb({**good, "v": 99}),
               msgpack.packb({**good, "run": "other-run"}), msgpack.packb({**good, "sender": "agent-9"}),
               msgpack.packb({**good, "rows": [{**good["rows"][0], "destination": [5.0, -1.0]}]}),
               msgpack.packb({**good, "rows": [{**good["rows"][0], "uav": 2}]}),      # a row that is not its own
               msgpack.packb({**good, "step": "x"}),
               b"\x00" * (2 << 20), *wrong]
    stats, lock = [], threading.Lock()
    with cluster(tmp_path) as c:
        c.router()
        with client_session(c.endpoint) as session:
            sub = collect(session, keys.all_stats(RUN), NodeStats, Limits.of(scenario), stats, lock)
            world, agents = start_team(c, tmp_path, args)
            c.wait_for_log("world", "agent 3 is alive", 30)
            targets = [keys.world_status(RUN), keys.stats(RUN, "world", 0)] + [
                keys.uav(RUN, k, topic) for k in (1, 2, 3) for topic in ("sensors", "cmd", "beacon")]
            sent = flood(session, world, targets, hostile, 20, 20_000)
            assert c.wait(world, 120) == 0
            for proc in agents.values():
                assert c.wait(proc, 30) == 0
            time.sleep(1.2)
            sub.undeclare()
    assert sent > 500
    dropped = {}
    for _, m in stats:
        dropped[m.sender] = max(dropped.get(m.sender, 0), m.dropped)
    print(f"\nHOSTILE: sent {sent} bad messages ({len(hostile)} kinds) on {len(targets)} keys; dropped: {dropped}")
    assert dropped.get("world", 0) > 0 and all(dropped.get(f"agent-{k}", 0) > 0 for k in (1, 2, 3)), dropped
    team = RunBatch(scenario, labels, [seed], [0.0])
    for _ in range(steps):
        team.cycle()
    for k in (1, 2, 3):   # the noise changed nothing
        assert json.loads((tmp_path / f"uav-{k}.json").read_text())["q_motion"] == team.agents.motion.q[k - 1].tolist()


@pytest.mark.parametrize("endpoint", ["tcp/nohost", "udp/1.2.3.4", "tcp/127.0.0.1:99999"])
def test_wrong_endpoint_exits_2(tmp_path, endpoint):
    import subprocess
    result = subprocess.run([*PRL, "agent", "--uav", "1", "--connect", endpoint],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "expected proto/host:port" in result.stderr


def test_late_agent_joins_a_lockstep_mission_from_the_next_cycle(tmp_path):
    steps = 600
    args = ["--set", "run.clock=lockstep", "--set", "run.test_steps=10", "--set", "run.start_timeout_s=4",
            "--steps", str(steps)]      # long enough for agents 1 and 2 to start on a loaded machine (0.5 s was not)
    with cluster(tmp_path) as c:
        c.router()
        world = c.start("world", "world", *mission_args(c, RUN, *args, "--out", str(tmp_path / "out")))
        early = [c.start(f"agent-{k}", "agent", *mission_args(c, RUN, *args, "--uav", str(k), "--checkpoint",
                                                               str(tmp_path / f"uav-{k}.json"))) for k in (1, 2)]
        c.wait_for_log("world", "starting without agents [3]", 30)
        late = c.start("agent-3", "agent", *mission_args(c, RUN, *args, "--uav", "3", "--checkpoint",
                                                          str(tmp_path / "uav-3.json")))
        assert c.wait(world, 120) == 3           # incomplete: UAV 3 missed the first cycles
        for proc in [*early, late]:
            assert c.wait(proc, 30) == 0
        assert "no beacon from peers" not in c.log("agent-1") + c.log("agent-2")
    uavs = json.loads((tmp_path / "out" / "world-result.json").read_text())["uavs"]
    assert uavs["1"]["lost"] == uavs["2"]["lost"] == [] and uavs["1"]["decided"] == steps + 10
    late_row = uavs["3"]["lost"]
    assert len(late_row) == 1 and late_row[0]["from_cycle"] == 0 and late_row[0]["seconds"] is None  # never came
    missed = steps + 10 - uavs["3"]["decided"]      # back during cycle to_cycle, it joins at that or the next one
    assert 0 < late_row[0]["to_cycle"] <= missed <= late_row[0]["to_cycle"] + 1, (late_row, missed)
    joined_for = json.loads((tmp_path / "uav-3.json").read_text())["step"]
    assert 0 < joined_for < json.loads((tmp_path / "uav-1.json").read_text())["step"] == steps


def test_async_mission_under_link_impairment_completes_and_learns(tmp_path, paper, labels):
    """20 % loss on every UAV link plus 20 % more on beacons, 10 +- 5 ms delay (half a 24 ms tick), beacons
    heard within 1.2 units; a faster epsilon decay keeps the mission short (1000 cycles: see the slowed-agent test).
    Impaired async runs learn less well and vary more than in-process ones: a 150-cycle test once scored 4.55
    (1.30x) in CI; six 400-cycle tests on 2026-12-16 scored 5.50-7.56 (1.57-2.16x). Hence 400 and 1.25x."""
    steps, test_steps = 1000, 400
    args = ["--set", "run.clock=async", "--set", "run.time_scale=50", "--set", f"run.test_steps={test_steps}",
            "--steps", str(steps), "--seed", "5", "--set", "learning.epsilon_decay=0.996",
            "--set", "link.loss=0.2", "--set", "link.beacon_loss=0.2", "--set", "link.delay_s=0.01",
            "--set", "link.jitter_s=0.005", "--set", "link.comm_range=1.2"]
    with cluster(tmp_path) as c:
        c.router()
        world, agents = start_team(c, tmp_path, args)
        assert c.wait(world, 120) == 0
        for proc in agents.values():
            assert c.wait(proc, 30) == 0
    result = json.loads((tmp_path / "out" / "world-result.json").read_text())
    before = evaluate(paper, labels, list(range(10)), None, None, 200).mean()
    assert result["steps"] == steps + test_steps
    assert result["avg_reward_test"] > 1.25 * before, (result, before)
