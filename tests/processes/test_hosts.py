"""Agent hosts over zenoh: processes of many UAVs each, through a real router on loopback.

A lockstep team10 mission with hosts of 3 and 7 UAVs equals the in-process runner bit for bit while hostile messages
flood the hosted UAVs' keys (dropped and counted by the UAV they were aimed at); a hosted UAV whose checkpoint is
broken is left out and reported while the others of its process run the mission."""

from __future__ import annotations

import json
import os
import threading
import time

import msgpack

from common import keys
from common.config import load_scenario
from common.messages import BeaconBundle, Limits, NodeStats, WorldState
from tests.support.cluster import client_session, cluster, mission_args
from tests.support.equality import assert_equals_runner
from tests.support.traffic import collect, flood

RUN = "t1"


def test_hosts_equal_the_in_process_runner_under_a_hostile_flood(tmp_path):
    steps, test_steps = 60, 10
    scenario = load_scenario("team10", {"run.clock": "lockstep", "run.train_steps": steps,
                                        "run.test_steps": test_steps})
    args = ["team10", "--set", "run.clock=lockstep", "--set", f"run.test_steps={test_steps}", "--steps", str(steps)]
    good = BeaconBundle(run=RUN, sender="host-4-10", step=0, seq=0, sim_time=0.0, wall_time=0.0,
                        rows=[{"uav": 5, "pos": [1.0, 1.0], "aim": 0, "tracked": [0]}]).to_dict()
    hostile = [os.urandom(40), b"", msgpack.packb([1, 2]), msgpack.packb({**good, "v": 99}),
               msgpack.packb({**good, "sender": "agent-9"}), msgpack.packb({**good, "step": "x"}),
               msgpack.packb({**good, "rows": [{**good["rows"][0], "uav": 2}]})]     # a row of another's UAV
    # each host's own sensors, and beacons on the hosts' keys and on keys of UAVs of theirs
    targets = [keys.sensors(RUN, uavs) for uavs in ([1, 2, 3], list(range(4, 11)))] + [
        keys.beacon(RUN, uavs) for uavs in ([1, 2, 3], list(range(4, 11)), [2], [5, 6], [9])]
    states, stats, lock = [], [], threading.Lock()
    with cluster(tmp_path) as c:
        c.router()
        with client_session(c.endpoint) as session:
            subs = [collect(session, keys.world_state(RUN), WorldState, Limits.of(scenario), states, lock),
                    collect(session, keys.all_stats(RUN), NodeStats, Limits.of(scenario), stats, lock)]
            world = c.start("world", "world", *mission_args(c, RUN, *args, "--out", str(tmp_path / "out")))
            hosts = [c.start(name, "agent", *mission_args(c, RUN, *args, "--uav", uavs, "--checkpoint-dir",
                                                          str(tmp_path / "ckpt")))
                     for name, uavs in (("host-1-3", "1-3"), ("host-4-10", "4-10"))]
            for k in range(1, 11):          # both hosts' UAVs subscribed (each declares its token after that)
                c.wait_for_log("world", f"agent {k} is alive", 30)
            sent = flood(session, world, targets, hostile, 15, 5_000)
            assert c.wait(world, 120) == 0
            for proc in hosts:
                assert c.wait(proc, 30) == 0
            time.sleep(1.2)
            for sub in subs:
                sub.undeclare()
    dropped = {}
    for _, m in stats:
        dropped[m.sender] = max(dropped.get(m.sender, 0), m.dropped)
    assert sent > 100 and all(dropped.get(host, 0) > 0 for host in ("host-1-3", "host-4-10")), dropped
    assert_equals_runner(scenario, {m.step: m for _, m in states}, tmp_path / "ckpt",
                         tmp_path / "out" / "world-result.json")


def test_a_hosted_uav_with_a_broken_checkpoint_is_left_out_and_the_others_run(tmp_path):
    args = ["--set", "run.clock=lockstep", "--set", "run.test_steps=5", "--set", "run.start_timeout_s=1",
            "--set", "run.lockstep_timeout_s=0.2", "--steps", "20"]
    folder = tmp_path / "ckpt"
    folder.mkdir()
    (folder / "uav-2.ckpt.json").write_text("{ not a checkpoint")
    with cluster(tmp_path) as c:
        c.router()
        world = c.start("world", "world", *mission_args(c, RUN, *args, "--out", str(tmp_path / "out")))
        host = c.start("host", "agent", *mission_args(c, RUN, *args, "--uav", "1-3", "--checkpoint-dir", str(folder)))
        assert c.wait(world, 120) == 3           # incomplete: UAV 2 never came
        assert c.wait(host, 30) == 2             # it ran, and says a UAV of it could not
        log = c.log("host")
    assert "UAV 2 is left out of this process" in log and "uav-2.ckpt.json" in log
    assert "starting without agents [2]" in c.log("world")
    uavs = json.loads((tmp_path / "out" / "world-result.json").read_text())["uavs"]
    assert uavs["2"]["decided"] == 0 and uavs["2"]["lost"][0]["to_cycle"] is None and uavs["1"]["lost"] == []
    for k in (1, 3):
        assert json.loads((folder / f"uav-{k}.ckpt.json").read_text())["step"] == 20
    assert (folder / "uav-2.ckpt.json").read_text() == "{ not a checkpoint"      # left as it was
