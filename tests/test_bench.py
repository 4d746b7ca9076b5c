"""Every benchmark runs with tiny sizes and writes its JSON report, so none of them rots (no timing checks)."""

from __future__ import annotations

import json
import subprocess

import pytest
from cluster import PRL


@pytest.mark.parametrize("name,args,expected", [
    ("core", ["--seconds", "0.2", "--batch", "2", "--scaled", "team10", "team300"], "team300_300x600_decisions_per_s"),
    ("zenoh", ["--round-trips", "50", "--flood", "500"], "oneway_256B_msgs_per_s"),
    ("lockstep", ["--cycles", "20"], "lockstep3_cycle_over_rtt"),
    ("async", ["--cycles", "40", "--time-scale", "100"], "async_latency_p50_ms"),
    ("record", ["--messages", "300", "--cycles", "20", "--repeats", "1"], "lockstep3_recorded_lost_messages"),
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
    elif name == "lockstep":  # the parts of a cycle are disjoint intervals within it
        parts = [figures[f"lockstep3_{p}_us"] for p in ("sense_move", "wait_move", "fly_sense_align", "wait_align",
                                                         "ground_truth")]
        assert all(p > 0 for p in parts) and sum(parts) <= figures["lockstep3_cycle_us"]
    else:
        assert figures[expected] > 0
    assert data["machine"]["cores"] >= 1 and "eclipse-zenoh" in data["machine"]["versions"]
