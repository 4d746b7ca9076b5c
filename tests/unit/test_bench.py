"""The benchmarks' pure parts: the CPU sampler, and the bundle benchmark's bundle (every row, checked strictly)."""

from __future__ import annotations

import pytest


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
