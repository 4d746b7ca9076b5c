"""Every benchmark runs with tiny sizes and writes its JSON report, so none of them rots (no timing checks)."""

from __future__ import annotations

import json
import math
import subprocess

import pytest

from tests.support.cluster import PRL


@pytest.mark.parametrize("name,args,expected", [
    ("core", ["--seconds", "0.2", "--batch", "2", "--scaled", "team10", "team300"], "team300_300x600_decisions_per_s"),
    ("zenoh", ["--round-trips", "50", "--flood", "500", "--siblings", "300"], "sibling_receive_undeclared_over_declared"),
    ("lockstep", ["--cycles", "300"], "lockstep3_cycle_over_rtt"),   # long enough for CPU samples mid-mission
    ("async", ["--cycles", "40", "--time-scale", "100"], "async_latency_p50_ms"),
    ("async", ["team10", "--cycles", "20", "--time-scale", "40", "--agents-per-process", "5", "--fastest"],
     "async_team10_fastest_tick_every_uav_decides_ms"),
    ("lockstep", ["team10", "--cycles", "80", "--agents-per-process", "4", "--record"], "team10_k4_cpu_over_budget"),
    ("bundle", ["team30", "--bursts", "3"], "per_uav_over_bundle"),
    ("record", ["--messages", "300", "--cycles", "20", "--repeats", "1"], "lockstep3_recorded_lost_messages"),
    ("sweep", ["--runs", "2", "--steps", "20"], "sweep_dask_over_local"),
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
        # a bundle per process and kind (sensors and commands twice, a beacon, learning) and the world state
        assert 6 * 3 + 1 <= figures["team10_k4_msgs_per_cycle"] < 6 * 10
        assert figures["team10_k4_rss_host_max_mb"] > 0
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
