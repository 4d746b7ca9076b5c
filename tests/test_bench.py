"""Every benchmark runs with tiny sizes and writes its JSON report, so none of them rots (no timing checks)."""

from __future__ import annotations

import json
import math
import subprocess

import pytest
from cluster import PRL


@pytest.mark.processes
@pytest.mark.parametrize("name,args,expected", [
    ("core", ["--seconds", "0.2", "--batch", "2", "--scaled", "team10", "team300"], "team300_300x600_decisions_per_s"),
    ("zenoh", ["--round-trips", "50", "--flood", "500", "--siblings", "300"], "sibling_receive_undeclared_over_declared"),
    ("lockstep", ["--cycles", "300"], "lockstep3_cycle_over_rtt"),   # long enough for CPU samples mid-mission
    ("async", ["--cycles", "40", "--time-scale", "100"], "async_latency_p50_ms"),
    ("async", ["team10", "--cycles", "20", "--time-scale", "40", "--agents-per-process", "5", "--fastest"],
     "async_team10_fastest_tick_every_uav_decides_ms"),
    ("lockstep", ["team10", "--cycles", "150", "--agents-per-process", "4", "--record"], "team10_k4_cpu_over_budget"),
    ("bundle", ["team30", "--bursts", "3"], "per_uav_over_bundle"),
    ("record", ["--messages", "300", "--cycles", "20", "--repeats", "1"], "lockstep3_recorded_lost_messages"),
    ("sweep", ["--runs", "2", "--steps", "40"], "sweep_dask_over_local"),
    ("env", ["--seconds", "0.2", "--team", "team10", "--cycles", "5", "--workers", "1"],
     "team10_greedy_in_host_decisions_per_s"),
])
def test_benchmark_runs_and_reports(tmp_path, name, args, expected):
    result = subprocess.run([*PRL, "bench", name, *args], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    reports = list((tmp_path / "logs" / "bench").glob(f"{name}-*.json"))
    assert len(reports) == 1
    data = json.loads(reports[0].read_text())
    figures = data["figures"]
    assert expected in figures
    if name == "record":     # a niced recorder still records everything, of the flood and of the missions
        assert figures["record_lost_messages"] == 0 and figures["lockstep3_recorded_lost_messages"] == 0
    elif name == "lockstep" and "--record" in args:     # hosts of 4, 4 and 2 UAVs, recorded whole
        assert figures["team10_k4_agent_processes"] == 3 and figures["team10_k4_recorded_lost"] == 0
        assert figures["team10_k4_msgs_per_cycle"] >= 6 * 10 and figures["team10_k4_rss_host_max_mb"] > 0
        per_msg = [figures[f"team10_k4_cpu_per_msg_{p}_us"] for p in ("world", "host-1-4", "recorder", "router")]
        assert all(us > 0 for us in per_msg) and figures["team10_k4_cpu_over_model"] > 1, per_msg
    elif name == "lockstep":  # the parts of a cycle are disjoint intervals within it
        parts = [figures[f"lockstep3_{p}_us"] for p in ("sense_move", "wait_move", "fly_sense_align", "wait_align",
                                                         "ground_truth")]
        assert all(p > 0 for p in parts) and sum(parts) <= figures["lockstep3_cycle_us"]
        cores = data["machine"]["cores"]   # no process, nor all of them, can use more than the machine's cores
        cpu = [figures[f"lockstep3_cpu_{p}_us"] for p in ("world", "agent_mean", "agent_max", "router")]
        assert all(0 < us <= cores * figures["lockstep3_cycle_us"] for us in cpu), cpu
        assert 0 < figures["lockstep3_cores_busy"] <= cores * 1.05
    elif name == "sweep":    # both backends gave the same bits
        assert figures["sweep_results_identical"] == 1 and figures[expected] > 0
    elif name == "env":      # every figure measured, the PettingZoo benchmark's parsed from its output
        assert all(v > 0 for v in figures.values()), figures
    elif "--fastest" in args:   # the fastest tick kept is one at which every UAV decided; nan if the first failed
        ticks = {k.removesuffix("_min_decisions_per_tick"): v for k, v in figures.items()
                 if k.endswith("_min_decisions_per_tick")}
        first = max(ticks, key=lambda tag: int(tag.split("tick")[-1].removesuffix("ms")))
        if math.isnan(figures[expected]):
            assert ticks[first] < 0.99, ticks
        else:
            assert ticks[f"async_team10_tick{figures[expected]:.0f}ms"] >= 0.99, ticks
    else:
        assert figures[expected] > 0
    assert data["machine"]["cores"] >= 1 and "eclipse-zenoh" in data["machine"]["versions"]


def test_cpu_sampler_counts_only_the_middle_of_a_mission_and_whole_processes_as_cores():
    from prl.bench.cpu import CpuSampler
    sampler = CpuSampler({"world": "/proc/1/stat", "main": "/proc/1/task/1/stat"})
    # 1 s apart; the world uses 0.5 s of CPU per second, half of it on its main thread; the first and last
    # samples are within the margins of a mission from t=0 to t=10 and must not count
    sampler.samples = [(0.1, {"world": 0.0, "main": 0.0})] + [
        (float(t), {"world": 0.5 * t + (5.0 if t > 9 else 0.0), "main": 0.25 * t}) for t in range(1, 11)]
    figures = sampler.per_cycle_us(0.0, 10.0, cycles_per_s=100.0)
    assert figures == pytest.approx({"world": 5000.0, "main": 2500.0, "cores_busy": 0.5})
    assert sampler.per_cycle_us(0.0, 1.0, 100.0) == {}         # no samples well inside a 1 s mission


def test_cpu_of_a_process_grows_with_its_work_and_is_none_once_it_is_gone():
    import os
    import time

    from prl.bench.cpu import cpu_s, stat_file
    before = cpu_s(stat_file(os.getpid()))
    deadline = time.process_time() + 0.3
    while time.process_time() < deadline:
        pass
    assert before is not None and cpu_s(stat_file(os.getpid())) >= before + 0.2
    assert cpu_s(stat_file(os.getpid(), os.getpid())) > 0
    assert cpu_s(stat_file(2 ** 22 + 7)) is None       # above Linux's largest pid


def test_the_bundle_of_the_bundle_benchmark_carries_every_row_and_is_checked_as_strictly_as_sensors():
    import msgspec
    import numpy as np

    from common.config import load_scenario
    from common.messages import Limits, MessageError
    from common.observation import MOVE
    from common.rng import make_rng
    from prl.bench.bundle import RUN, bundle_of, check_bundle
    from world.dynamics import World
    from world.sensors import LISTED, listings, observe

    s = load_scenario("team30")
    world = World(s.world, s.model.move_step, [make_rng(3, "world")])
    obs = observe(world, MOVE)
    header, limits, k = (RUN, "world", 1, 0, 1.2, 0.0), Limits.of(s), 20
    payload = bundle_of(obs, k, header)
    got, rows = check_bundle(payload, limits, RUN), [dict(zip(LISTED, row)) for row in listings(world)[:k]]
    peer_ends, target_ends = np.cumsum(got["uav_counts"]), np.cumsum(got["target_counts"])
    for i, row in enumerate(rows):
        p, t = slice(peer_ends[i] - got["uav_counts"][i], peer_ends[i]), slice(target_ends[i] - got["target_counts"][i],
                                                                               target_ends[i])
        assert got["own_pos"][i].tolist() == row["own_pos"] and got["uav_ids"][p].tolist() == row["uav_ids"]
        assert got["target_ids"][t].tolist() == row["target_ids"]
        assert got["target_pos"].reshape(-1, 2)[t].tolist() == row["target_pos"]
    assert sum(map(len, (r["uav_ids"] for r in rows))) > k          # rows of several peers: the order check bites

    bundle = msgspec.msgpack.Decoder().decode(payload)
    def refused(**change):
        with pytest.raises(MessageError):
            check_bundle(msgspec.msgpack.encode({**bundle, **change}), limits, RUN)
    ids = np.frombuffer(bundle["uav_ids"], dtype=np.int64).copy()
    first = int(np.argmax(np.frombuffer(bundle["uav_counts"], dtype=np.int64) > 1))
    start = int(np.frombuffer(bundle["uav_counts"], dtype=np.int64)[:first].sum())
    ids[start], ids[start + 1] = ids[start + 1], ids[start]        # a row's peers out of order
    refused(uav_ids=ids.tobytes())
    refused(uav_ids=bundle["uav_ids"][:-8])                        # one id short of the counts
    refused(own_pos=(np.frombuffer(bundle["own_pos"]) + s.world.arena_side).tobytes())
    refused(run="another")
    refused(extra=1)
