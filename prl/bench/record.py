"""`prl bench record`: the recorder's sustained throughput without loss, the slowdown it causes to a lockstep run
(the same lockstep mission with and without a recorder, in the same run), and the CPU per message of its MCAP
writer against the mcap library's on the same messages."""

from __future__ import annotations

import io
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as LibraryWriter

from prl.bench.cpu import stat_file
from prl.bench.distributed import bench_router, lockstep_mission, lockstep_scenario_args
from prl.bench.recorder_process import lost_messages, start_recorder, stop_recorder
from prl.bench.report import report
from prl.recording.mcap_writer import Writer
from prl.recording.reading import read_mcap
from prl.recording.writer import CHUNK_SIZE
from prl.runtime.launch import launch


def recorder_throughput(endpoint: str, folder: Path, count: int, priority: str) -> dict[str, float]:
    """A flood of `count` valid messages: publisher rate, recorder rate, and whether all were recorded."""
    rec = start_recorder(endpoint, "flood", folder, "flood-rec", priority)
    start = time.monotonic()
    flood = launch([sys.executable, "-m", "prl.bench.flood", endpoint, "flood", str(count)], folder / "flood.log")
    flood.wait(600)
    sent_s = time.monotonic() - start
    time.sleep(1.0)
    stop_recorder(rec, folder / "flood-rec.log")
    contents = read_mcap(next((folder / "flood-rec").glob("*.mcap")))
    counts = {k: json.loads(v) for k, v in contents.metadata_named("prl.counts").items()}
    row = counts.get("prl/flood/uav/1/learning", {})
    times = sorted(m.publish_time for m in contents.messages if contents.topic(m) == "prl/flood/uav/1/learning")
    span_s = (times[-1] - times[0]) / 1e9 if len(times) > 1 else float("nan")
    size = len(next(m.data for m in contents.messages if contents.topic(m) == "prl/flood/uav/1/learning"))
    return {"record_flood_messages": count, "record_recorded_messages": row.get("recorded", 0),
            "record_lost_messages": count - row.get("recorded", 0), "record_gaps": len(row.get("gaps", [])),
            "record_msgs_per_s": count / span_s, "record_json_bytes_per_s": count * size / span_s,
            "record_publisher_wall_s": sent_s}


def recording_slowdown(endpoint: str, folder: Path, cycles: int, repeats: int, priority: str) -> dict[str, float]:
    """Lockstep runs without and with a recorder, interleaved `repeats` times (the machine's noise drifts):
    the median rates, the median of the pairs' slowdowns, what the recorders lost, and the medians of the
    recorder's CPU per cycle (all of it, and its main thread's: the recording, while zenoh's threads receive) and
    of the cores the mission kept busy without and with it."""
    plain, recorded, lost = [], [], 0
    for i in range(repeats):
        plain.append(lockstep_mission(endpoint, folder, cycles, None))
        rec = start_recorder(endpoint, "bench", folder, f"lockstep-rec-{i}", priority, lockstep_scenario_args(None, cycles))
        try:
            recorded.append(lockstep_mission(endpoint, folder, cycles, None, {
                "recorder": stat_file(rec.pid), "recorder_main_thread": stat_file(rec.pid, rec.pid)}))
        finally:
            stop_recorder(rec, folder / f"lockstep-rec-{i}.log")
        lost += lost_messages(folder / f"lockstep-rec-{i}")
    plain_rates, recorded_rates = ([r["steps"] / r["mission_wall_s"] for r in runs] for runs in (plain, recorded))
    slowdowns = [100 * (p / r - 1) for p, r in zip(plain_rates, recorded_rates)]
    figures = {"lockstep3_cycles_per_s_without_recorder": float(np.median(plain_rates)),
               "lockstep3_cycles_per_s_with_recorder": float(np.median(recorded_rates)),
               "lockstep3_recording_slowdown_pct": float(np.median(slowdowns)),
               "lockstep3_recording_slowdown_max_pct": max(slowdowns),
               "lockstep3_recorded_lost_messages": lost}
    cpu = {"lockstep3_recorder_cpu_us": [r["cpu_per_cycle_us"].get("recorder") for r in recorded],
           "lockstep3_recorder_main_thread_cpu_us": [r["cpu_per_cycle_us"].get("recorder_main_thread")
                                                     for r in recorded],
           "lockstep3_cores_busy_without_recorder": [r["cpu_per_cycle_us"].get("cores_busy") for r in plain],
           "lockstep3_cores_busy_with_recorder": [r["cpu_per_cycle_us"].get("cores_busy") for r in recorded]}
    figures.update({name: float(np.median(values)) for name, values in cpu.items() if None not in values})
    return figures


def writer_cpu_us(count: int, channels: int = 5000) -> dict[str, float]:
    """CPU per message of writing `count` ~350-byte messages round-robin on `channels` channels (a 1000-UAV team's
    keys) to an in-memory MCAP: our writer, the mcap library's, and their ratio, measured alternately twice."""
    payloads = [bytes([97 + i % 26]) * (300 + i) for i in range(64)]
    best: dict[str, float] = {}
    makers: list[Callable[[io.BytesIO], Writer | LibraryWriter]] = [
        lambda out: Writer(out, CHUNK_SIZE),
        lambda out: LibraryWriter(out, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)]
    for make in makers * 2:
        writer = make(io.BytesIO())
        writer.start(profile="", library="bench")
        schema = writer.register_schema("s", "jsonschema", b"{}")
        ids = [writer.register_channel(f"/c/{i}", "json", schema) for i in range(channels)]
        start = time.process_time()
        for i in range(count):
            writer.add_message(ids[i % channels], i, payloads[i % 64], i, i)
        writer.finish()
        name = "library" if isinstance(writer, LibraryWriter) else "ours"
        best[name] = min(best.get(name, float("inf")), 1e6 * (time.process_time() - start) / count)
    return {"mcap_writer_cpu_us": best["ours"], "mcap_library_writer_cpu_us": best["library"],
            "mcap_library_over_writer": best["library"] / best["ours"]}


def bench_record(count: int = 50_000, cycles: int = 500, repeats: int = 3, priority: str = "low") -> dict[str, float]:
    with bench_router() as router:
        figures = recorder_throughput(router.endpoint, router.folder, count, priority)
        figures.update(recording_slowdown(router.endpoint, router.folder, cycles, repeats, priority))
    figures.update(writer_cpu_us(count))
    report("record", f"prl bench record: recorder throughput without loss, lockstep slowdown (priority {priority})",
           figures, {"messages": count, "cycles": cycles, "repeats": repeats, "priority": priority})
    return figures
