"""Recording: a lockstep mission's MCAP holds exactly what every publisher sent, losslessly, every JSON
message validates against its channel's schema (the scene against the official Foxglove schema), a
SIGKILLed recorder keeps what it had flushed, SIGINT finishes the file, and the log tools run."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from importlib import resources
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from common import keys
from common.messages import Limits, NodeStats
from prl.recording.channels import message_type
from prl.recording.reading import read_mcap
from prl.runtime.launch import prl_command
from tests.support.cluster import client_session, cluster, free_endpoint

PRL = prl_command()
CYCLES_TRAIN, CYCLES_TEST = 250, 50


@pytest.fixture(scope="module")
def lockstep_recording(tmp_path_factory):
    """A 300-cycle lockstep paper mission under `prl up`, recorded, with everything the test itself heard."""
    folder = tmp_path_factory.mktemp("rec")
    endpoint, run = free_endpoint(), "rec1"
    heard, lock = {}, threading.Lock()
    up = subprocess.Popen([*PRL, "up", "--clock", "lockstep", "--steps", str(CYCLES_TRAIN), "--set",
                           f"run.test_steps={CYCLES_TEST}", "--run", run, "--listen", endpoint, "--out", str(folder)],
                          stdout=open(folder / "up.out", "wb"), stderr=open(folder / "up.err", "wb"))
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                with client_session(endpoint) as session:
                    def on_sample(sample):
                        with lock:
                            heard[(str(sample.key_expr), len(heard))] = sample.payload.to_bytes()
                    sub = session.declare_subscriber(keys.everything(run), on_sample)
                    assert up.wait(300) == 0, (folder / "up.err").read_text()[-3000:]
                    sub.undeclare()
                break
            except Exception as exc:  # noqa: BLE001 - the router may not be up yet
                if "Unable to connect" not in str(exc) and "Timeout" not in str(exc):
                    raise
                time.sleep(0.2)
    finally:
        if up.poll() is None:
            up.kill()
            up.wait(10)
    files = sorted(folder.glob("*.mcap"))
    assert len(files) == 1, list(folder.iterdir())
    return files[0], heard, run


@pytest.mark.xdist_group("lockstep_recording")     # one worker makes the mission, its tests share it
def test_lockstep_file_holds_every_sent_message_once(lockstep_recording):
    path, _, run = lockstep_recording
    contents = read_mcap(path)
    assert contents.complete
    counts = {k: json.loads(v) for k, v in contents.metadata_named("prl.counts").items()}
    per_cycle = [keys.world_state(run)] + [keys.uav(run, k, t) for k in (1, 2, 3) for t in ("beacon", "learning")]
    for key in per_cycle:
        assert counts[key]["recorded"] == counts[key]["reported"] == CYCLES_TRAIN + CYCLES_TEST, key
    for key in [keys.uav(run, k, t) for k in (1, 2, 3) for t in ("sensors", "cmd")]:
        assert counts[key]["recorded"] == counts[key]["reported"] == 2 * (CYCLES_TRAIN + CYCLES_TEST), key
    for key, row in counts.items():
        assert row["recorded"] == row["reported"] and not row["gaps"] and not row["repeats"], (key, row)
    seqs = {}
    for m in contents.messages:
        topic = contents.topic(m)
        if message_type(topic) is not None:
            seqs.setdefault(topic, []).append(json.loads(m.data)["seq"])
    for topic, s in seqs.items():
        assert sorted(s) == list(range(len(s))), f"{topic}: not every sequence number exactly once"


def test_inspect_plot_and_replay_on_a_recorded_file(lockstep_recording, tmp_path):
    path, _, run = lockstep_recording
    out = subprocess.run([*PRL, "inspect", str(path), "--json"], capture_output=True, text=True, timeout=120)
    info = json.loads(out.stdout)
    assert info["complete"] and info["topics"][keys.world_state(run)]["count"] == CYCLES_TRAIN + CYCLES_TEST
    assert set(info["rewards"]) == {"1", "2", "3"} and not info["gaps"]
    assert "reward per UAV" in subprocess.run([*PRL, "inspect", str(path)], capture_output=True, text=True,
                                              timeout=120).stdout
    subprocess.run([*PRL, "plot", str(path), "--out", str(tmp_path / "plots")], check=True, timeout=120)
    for png in ("reward.png", "fig2_arena.png", "fig3_sensor_q.png", "fig4_motion_q.png"):
        assert (tmp_path / "plots" / png).stat().st_size > 1000
    with cluster(tmp_path) as c:
        c.router()
        got = []
        with client_session(c.endpoint) as session:
            sub = session.declare_subscriber(keys.world_state("again"), got.append)
            result = subprocess.run([*PRL, "replay", str(path), "--run", "again", "--speed", "0", "--connect",
                                     c.endpoint], capture_output=True, text=True, timeout=120)
            assert result.returncode == 0, result.stderr
            time.sleep(1.0)
            sub.undeclare()
    assert len(got) == CYCLES_TRAIN + CYCLES_TEST


def _recorded_mission(tmp_path: Path, stop_signal: signal.Signals, run_for_s: float):
    """An async mission with `prl record` as its own process, stopped by `stop_signal` after run_for_s; returns the
    file, the wall times of the world states the test heard before the stop, and the recorder's own counts as its
    stats reported them: (wall time heard, messages recorded)."""
    published, reported = [], []
    args = ["--set", "run.clock=async", "--set", "run.time_scale=40", "--steps", "100000", "--run", "k1"]

    def note_count(sample) -> None:
        reported.append((time.time(), NodeStats.decode(sample.payload.to_bytes(), Limits(3, 6, 2.0)).msgs_in))

    with cluster(tmp_path) as c:
        c.router()
        with client_session(c.endpoint) as session:
            sub = session.declare_subscriber(keys.world_state("k1"),
                                             lambda s: published.append(time.time()))
            stats = session.declare_subscriber(keys.stats("k1", "recorder", 0), note_count)
            rec = c.start("recorder", "record", *args, "--connect", c.endpoint, "--out", str(tmp_path / "rec"))
            c.wait_for_log("recorder", "RECORDING", 20)
            c.start("world", "world", *args, "--connect", c.endpoint)
            for k in (1, 2, 3):
                c.start(f"agent-{k}", "agent", *args, "--connect", c.endpoint, "--uav", str(k))
            deadline = time.monotonic() + 30
            while len(published) < 20 and time.monotonic() < deadline:
                time.sleep(0.1)
            time.sleep(run_for_s)
            killed_at = time.time()
            rec.send_signal(stop_signal)
            rec.wait(90)              # SIGINT: it writes its backlog first, 20 s and more on a loaded machine
            sub.undeclare()
            stats.undeclare()
    return (next((tmp_path / "rec").glob("*.mcap")), [t for t in published if t <= killed_at],
            [(t, n) for t, n in reported if t <= killed_at], killed_at)


def test_sigkilled_recorder_keeps_what_it_had_flushed(tmp_path):
    """SIGKILL loses what the recorder had not flushed (every 0.5 s) and what was still queued for it. The first is
    its own doing and checked exactly: every message its stats said it had recorded 1.5 s before the kill (the flush
    interval and a second of slack for a loaded machine) is in the file. The queue depends on the load, so it
    is not bounded here (62 of 104 states were lost once beside the suite's other missions on 2 cores)."""
    path, published, reported, killed_at = _recorded_mission(tmp_path, signal.SIGKILL, 4.0)
    contents = read_mcap(path)
    assert not contents.complete
    on_wire = [m for m in contents.messages if contents.topic(m).startswith("prl/")]
    flushed = [n for t, n in reported if t <= killed_at - 1.5]
    assert flushed and flushed[-1] > 0, reported
    assert len(on_wire) >= flushed[-1], (len(on_wire), reported)
    steps = [json.loads(m.data)["step"] for m in contents.messages if contents.topic(m) == keys.world_state("k1")]
    assert steps == list(range(len(steps))) and 0 < len(steps) <= len(published), (steps[-3:], len(published))
    out = subprocess.run([*PRL, "inspect", str(path)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "DAMAGED" in out.stdout and "Traceback" not in out.stderr
    fixed = tmp_path / "fixed.mcap"
    out = subprocess.run([*PRL, "recover", str(path), "--out", str(fixed)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "verified" in out.stdout
    with open(fixed, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == len(contents.messages)


def test_sigint_finishes_the_file_with_summary_and_index(tmp_path):
    path, published, _, _ = _recorded_mission(tmp_path, signal.SIGINT, 1.5)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        names = [m.name for m in reader.iter_metadata()]
    assert summary.statistics.message_count > 0 and summary.chunk_indexes
    assert "prl.counts" in names
    contents = read_mcap(path)
    states = [m for m in contents.messages if contents.topic(m) == keys.world_state("k1")]
    assert len(states) >= len(published) - 2


def test_damaged_and_foreign_files_get_clear_messages(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"hello, not mcap")
    out = subprocess.run([*PRL, "inspect", str(bad)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "not an MCAP file" in out.stderr and "Traceback" not in out.stderr


def websocket_advertisements(port: int, wanted: tuple[bytes, ...] = (b"/scene",), timeout_s: float = 15.0) -> bytes:
    """Open a Foxglove WebSocket connection on 127.0.0.1 and return what the server sends until every one of
    `wanted` has come (channels are advertised as they are first recorded, in no fixed order)."""
    import base64
    import os
    import socket
    s = socket.create_connection(("127.0.0.1", port), timeout=timeout_s)
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
               f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
               f"Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n").encode())
    data, deadline = b"", time.monotonic() + timeout_s
    while time.monotonic() < deadline and not all(w in data for w in wanted):
        try:
            chunk = s.recv(65536)
        except socket.timeout:
            break
        if not chunk:
            break
        data += chunk
    s.close()
    return data


def test_live_view_serves_the_channels_on_loopback(tmp_path):
    args = ["--set", "run.clock=async", "--set", "run.time_scale=40", "--steps", "100000", "--run", "live1"]
    with cluster(tmp_path) as c:
        c.router()
        c.start("recorder", "record", *args, "--connect", c.endpoint, "--out", str(tmp_path / "rec"), "--foxglove", "0")
        c.wait_for_log("recorder", "LIVE ws://127.0.0.1:", 20)
        port = int(c.log("recorder").split("LIVE ws://127.0.0.1:")[1].split()[0])
        c.start("world", "world", *args, "--connect", c.endpoint)
        for k in (1, 2, 3):
            c.start(f"agent-{k}", "agent", *args, "--connect", c.endpoint, "--uav", str(k))
        c.wait_for_log("world", "agent 3 is alive", 30)
        time.sleep(1.5)
        data = websocket_advertisements(port, (b"/scene", b"prl/live1/world/state"))
    assert b"101 Switching Protocols" in data and b"serverInfo" in data
    assert b'"advertise"' in data and b"/scene" in data and b"prl/live1/world/state" in data


@pytest.mark.parametrize("priority,expected", [("idle", "idle"), ("low", "nice 10"), ("normal", "nice 0")])
def test_recorder_priority_choices_set_the_process_scheduling(priority, expected):
    code = ("import os; from prl.runtime.lifecycle import lower_thread_priority as lower; lower(%r); "
            "print('idle' if os.sched_getscheduler(0) == os.SCHED_IDLE else f'nice {os.nice(0)}')" % priority)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == expected, out.stderr


def test_a_lowered_recorder_loses_nothing_on_a_saturated_machine(tmp_path, priority="idle"):
    """31 processes of a lockstep team30 mission on 2 cores starve a recorder at the lowest priority (SCHED_IDLE;
    nice 10, `--priority low`, is starved less and no longer tested apart), which must still hold everything (a
    recorder lowered as a whole process was starved past its zenoh lease and lost messages), and count it right
    (stats that came before the world's start time were once replayed out of order)."""
    with cluster(tmp_path) as c:
        c.router()
        args = ["team30", "--run", "sat", "--connect", c.endpoint]
        mission = [*args, "--set", "run.clock=lockstep", "--set", "run.test_steps=0", "--steps", "60"]
        rec = c.start("recorder", "record", *mission, "--out", str(tmp_path / "rec"), "--priority", priority)
        c.wait_for_log("recorder", "RECORDING", 20)
        world = c.start("world", "world", *mission)
        agents = [c.start(f"agent-{k}", "agent", *mission, "--uav", str(k)) for k in range(1, 31)]
        assert c.wait(world, 240) == 0
        for agent in agents:
            assert c.wait(agent, 30) == 0
        rec.send_signal(signal.SIGINT)
        assert c.wait(rec, 60) == 0
    contents = read_mcap(next((tmp_path / "rec").glob("*.mcap")))
    counts = {k: json.loads(v) for k, v in contents.metadata_named("prl.counts").items()}
    short = {k: row for k, row in counts.items() if row["reported"] != row["recorded"] or row["gaps"]}
    assert len(counts) > 30 * 4 and not short, short


def test_a_derived_channel_is_one_registered_function(tmp_path, paper):
    """Registering one function for a message type is all a new derived recording channel takes: the recorder
    (driven here without a router) writes it, with its schema, beside the message it derives from."""
    import logging
    from types import SimpleNamespace

    from common.messages import BeaconBundle
    from prl.recording import derived
    from prl.recording.recorder import Recorder

    @derived.derived(BeaconBundle, "prl.TrackedCount", {"type": "object", "properties": {"n": {"type": "integer"}}})
    def tracked_count(key, msg, log_time, scenario):
        return [(f"/tracked/uav/{row.uav}", {"n": len(row.tracked)}) for row in msg.rows]

    node = SimpleNamespace(run="r1", subscribe_polled=lambda key, capacity: (lambda: None, SimpleNamespace()),
                           watch_liveliness=lambda key, callback: None, announce=lambda: None)
    try:
        rec = Recorder(paper, node, tmp_path / "d.mcap", threading.Event(), logging.getLogger("test"))
        beacon = BeaconBundle(run="r1", sender="agent-2", step=3, seq=0, sim_time=3.6, wall_time=1.0,
                              rows=[{"uav": 2, "pos": [1.0, 1.0], "aim": 0, "tracked": [0, 3]}])
        rec._record(keys.beacon("r1", 2), beacon.encode(), 1.0)
        rec.mcap.finish({})
    finally:
        derived.CHANNELS.remove(next(c for c in derived.CHANNELS if c.derive is tracked_count))
    contents = read_mcap(tmp_path / "d.mcap")
    by_topic = contents.by_topic()
    assert [json.loads(m.data) for m in by_topic["/tracked/uav/2"]] == [{"n": 2}]
    assert len(by_topic[keys.beacon("r1", 2)]) == 1
    schema = contents.schemas[contents.channels[by_topic["/tracked/uav/2"][0].channel_id].schema_id]
    assert schema.name == "prl.TrackedCount" and json.loads(schema.data)["properties"]["n"] == {"type": "integer"}


def _replay_recorded(tmp_path: Path, source: Path, run: str) -> dict:
    """Replay `source` as run `run` while `prl record` records it; returns the new file's prl.counts."""
    out = tmp_path / run
    with cluster(tmp_path) as c:
        c.router()
        rec = c.start(f"record-{run}", "record", "--run", run, "--connect", c.endpoint, "--out", str(out))
        c.wait_for_log(f"record-{run}", "RECORDING", 30)
        time.sleep(0.5)
        result = subprocess.run([*PRL, "replay", str(source), "--run", run, "--speed", "0", "--connect", c.endpoint],
                                capture_output=True, text=True, timeout=120)
        assert result.returncode == 0, result.stderr
        time.sleep(1.0)
        rec.send_signal(signal.SIGINT)
        assert rec.wait(60) == 0, c.log(f"record-{run}")[-3000:]
        log = c.log(f"record-{run}")
    files = sorted(out.glob("*.mcap"))
    counts = {k: json.loads(v) for k, v in read_mcap(files[0]).metadata_named("prl.counts").items()}
    return {"log": log, "counts": counts}


def test_a_hosted_uavs_own_stream_reads_back_from_its_hosts_bundles(tmp_path, paper):
    """A host's bundles are recorded as they came; `prl inspect --uav K` lists K's rows of them (its sensors and its
    learning), each as K's own message with the bundle's step and seq, and nothing of the other UAVs. A UAV outside
    the recorded team is refused, exit 2."""
    import logging
    from types import SimpleNamespace

    from common.messages import LearningBundle, SensorsBundle
    from prl.recording.inspect import uav_stream
    from prl.recording.reading import Recording
    from prl.recording.recorder import Recorder

    node = SimpleNamespace(run="r1", subscribe_polled=lambda key, capacity: (lambda: None, SimpleNamespace()),
                           watch_liveliness=lambda key, callback: None, announce=lambda: None)
    rec = Recorder(paper, node, tmp_path / "h.mcap", threading.Event(), logging.getLogger("test"))
    q = [1.0, 2.0, 3.0, 4.0]
    for step in range(4):
        header = ("r1", "host-1-3", step, step, 1.2 * step, 1.0 + step)
        learning = [LearningBundle.row(k, ("train", float(10 * k + step), 0.5, q, q, 0.0, 0.0)) for k in (1, 2, 3)]
        rec._record(keys.learning("r1", [1, 2, 3]), LearningBundle.encode_row(header, (learning,)), 1.0)
        sensors = [SensorsBundle.row(k, ("move", "train", 0, [1.0, 1.0], [], [], [0], [[0.5, 0.5]], [2.0], []))
                   for k in (2, 3)]
        rec._record(keys.sensors("r1", [1, 2, 3]), SensorsBundle.encode_row(("r1", "world", *header[2:]), (sensors,)),
                    1.0)
    rec.mcap.finish({})
    stream = uav_stream(Recording(tmp_path / "h.mcap"), 2)
    assert [(line["type"], line["step"], line["uav"]) for line in stream] == [
        (kind, step, 2) for step in range(4) for kind in ("LearningBundle", "SensorsBundle")]
    assert [line["reward"] for line in stream if line["type"] == "LearningBundle"] == [20.0, 21.0, 22.0, 23.0]
    assert all(line["topic"] in (keys.learning("r1", [1, 2, 3]), keys.sensors("r1", [1, 2, 3])) for line in stream)
    out = subprocess.run([*PRL, "inspect", str(tmp_path / "h.mcap"), "--uav", "2"], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0 and [json.loads(line) for line in out.stdout.splitlines()] == stream
    refused = subprocess.run([*PRL, "inspect", str(tmp_path / "h.mcap"), "--uav", "9"], capture_output=True,
                             text=True, timeout=60)
    assert refused.returncode == 2 and "--uav 9: the recorded scenario's UAVs are 1..3" in refused.stderr


def test_a_replayed_recording_is_as_complete_as_its_source_and_keeps_its_real_gaps(lockstep_recording, tmp_path):
    from mcap.writer import CompressionType, Writer

    path, _, run = lockstep_recording
    clean = _replay_recorded(tmp_path, path, "replayed")
    assert "nothing lost" in clean["log"] and "SOME MESSAGES MISSING" not in clean["log"], clean["log"][-3000:]
    assert all(row["reported"] in (None, row["recorded"]) and not row["gaps"] for row in clean["counts"].values())

    # the same recording lacking one command of UAV 1: the replay must show that loss, not hide it
    contents = read_mcap(path)
    cmd_topic = keys.cmd(run, 1)
    dropped = next(m for m in contents.messages if contents.topic(m) == cmd_topic and m.sequence > 10)
    damaged = tmp_path / "lacking-one.mcap"
    with open(damaged, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start()
        schemas = {sid: writer.register_schema(s.name, s.encoding, s.data) for sid, s in contents.schemas.items()}
        channels = {cid: writer.register_channel(ch.topic, ch.message_encoding, schemas.get(ch.schema_id, 0))
                    for cid, ch in contents.channels.items()}
        for m in contents.messages:
            if m is not dropped:
                writer.add_message(channels[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence)
        for record in contents.metadata:
            writer.add_metadata(record.name, record.metadata)
        writer.finish()
    lossy = _replay_recorded(tmp_path, damaged, "replayed-lossy")
    assert "SOME MESSAGES MISSING" in lossy["log"]
    row = lossy["counts"][keys.cmd("replayed-lossy", 1)]
    assert len(row["gaps"]) == 1, row           # the original's gap, seen again


@pytest.mark.xdist_group("lockstep_recording")     # one worker makes the mission, its tests share it
def test_recording_is_lossless(lockstep_recording):
    path, heard, _ = lockstep_recording
    contents = read_mcap(path)
    recorded = {}
    for m in contents.messages:
        topic = contents.topic(m)
        if message_type(topic) is not None:
            content = json.loads(m.data)
            recorded[(topic, content["seq"], content["sender"])] = content
    import msgpack
    matched = 0
    for (key, _), payload in heard.items():
        original = msgpack.unpackb(payload, raw=False)
        assert recorded[(key, original["seq"], original["sender"])] == original
        matched += 1
    assert matched > 17 * (CYCLES_TRAIN + CYCLES_TEST)        # about 19 a cycle


@pytest.mark.xdist_group("lockstep_recording")     # one worker makes the mission, its tests share it
def test_recorded_messages_validate_against_their_schemas(lockstep_recording):
    """Every channel's first 150 messages and one in ten after (jsonschema is slow; the codec's own tests check
    every field against its schema)."""
    path, _, _ = lockstep_recording
    contents = read_mcap(path)
    validators = {sid: jsonschema.Draft202012Validator(json.loads(s.data)) for sid, s in contents.schemas.items()}
    official = json.loads(resources.files("prl.recording.foxglove_schemas").joinpath("SceneUpdate.json").read_text())
    checked, per_channel = {}, {}
    for m in contents.messages:
        seen = per_channel[m.channel_id] = per_channel.get(m.channel_id, 0) + 1
        if seen > 150 and seen % 10:       # every message of the first 150 per channel, then one in ten
            continue
        channel = contents.channels[m.channel_id]
        assert channel.message_encoding == "json"
        assert contents.schemas[channel.schema_id].encoding == "jsonschema"
        validators[channel.schema_id].validate(json.loads(m.data))
        name = contents.schemas[channel.schema_id].name
        checked[name] = checked.get(name, 0) + 1
    assert checked["foxglove.SceneUpdate"] == 150 + (CYCLES_TRAIN + CYCLES_TEST - 150) // 10
    scene = next(json.loads(m.data) for m in contents.messages if contents.topic(m) == "/scene")
    jsonschema.validate(scene, official)
    assert {e["id"] for e in scene["entities"]} >= {"arena", "uav/1", "uav/2", "uav/3", "target/0"}


@pytest.mark.xdist_group("lockstep_recording")     # one worker makes the mission, its tests share it
def test_file_has_metadata_timestamps_and_plot_channels(lockstep_recording):
    path, _, run = lockstep_recording
    with open(path, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = [a.name for a in reader.iter_attachments()]
    assert meta["prl.run"]["clock"] == "lockstep" and "[learning]" in meta["prl.run"]["scenario_toml"]
    assert meta["prl.run"]["recorder_cpu"] and meta["prl.run"]["recorder_numpy_simd"]   # why last bits may differ
    assert meta["prl.world"]["cpu"] and "numpy_simd_dispatched" in meta["prl.world"]
    assert meta["prl.world"]["host"] and attachments == ["paper.calibration.json"]
    contents = read_mcap(path)
    states = [m for m in contents.messages if contents.topic(m) == keys.world_state(run)]
    step_ns = [(json.loads(m.data)["step"], m.log_time) for m in states[:50]]
    (s0, t0), (s1, t1) = step_ns[0], step_ns[-1]
    assert t1 - t0 == pytest.approx((s1 - s0) * 1.2e9, abs=1e3)   # log time is simulated time
    plot = json.loads(next(m.data for m in contents.messages if contents.topic(m) == "/plot/uav/2"))
    assert {"reward", "epsilon", "sensor_q1", "motion_q4"} <= set(plot)


@pytest.mark.xdist_group("lockstep_recording")     # one worker makes the mission, its tests share it
def test_inspect_in_one_streaming_pass_says_what_the_whole_file_in_memory_holds(lockstep_recording):
    """Per-topic schemas, counts and log-time ranges, the time range and the reward means (the same floats) that
    `inspect_dict` keeps of one pass are those of every message held at once."""
    from prl.recording.inspect import inspect_dict
    from prl.recording.reading import Recording

    path, _, run = lockstep_recording
    info, contents = inspect_dict(Recording(path)), read_mcap(path)
    by_topic = contents.by_topic()
    assert list(info["topics"]) == sorted(by_topic)
    for topic, msgs in by_topic.items():
        schema = contents.schemas[contents.channels[msgs[0].channel_id].schema_id].name
        assert info["topics"][topic] == {"schema": schema, "count": len(msgs), "first_log_time_ns": min(
            m.log_time for m in msgs), "last_log_time_ns": max(m.log_time for m in msgs)}, topic
    times = [m.log_time for m in contents.messages]
    assert info["messages"] == len(times) and info["time_range_ns"] == [min(times), max(times)]
    assert info["metadata"] == {r.name: dict(r.metadata) for r in contents.metadata} and info["complete"]
    for k in (1, 2, 3):
        learning = [json.loads(m.data)["rows"][0] for m in by_topic[keys.uav(run, k, "learning")]]    # lone agents
        for mode in ("train", "test"):
            rewards = [m["reward"] for m in learning if m["mode"] == mode]
            assert info["rewards"][str(k)][f"{mode}_cycles"] == len(rewards)
            assert info["rewards"][str(k)][f"{mode}_mean_reward"] == float(np.mean(rewards))


@pytest.mark.xdist_group("lockstep_recording")     # one worker makes the mission, its tests share it
def test_foxglove_layout_points_at_channels_the_recorder_writes(lockstep_recording):
    path, _, _ = lockstep_recording
    contents = read_mcap(path)
    fields = {}
    for m in contents.messages:
        topic = contents.topic(m)
        if topic not in fields:
            fields[topic] = set(json.loads(m.data))
    layout = json.loads((Path(__file__).resolve().parents[2] / "deploy/foxglove/prl.layout.json").read_text())
    panels = layout["configById"]
    for pid, cfg in panels.items():
        for p in cfg.get("paths", []):
            topic, field = p["value"].rsplit(".", 1)
            assert topic in fields and field in fields[topic], (pid, p["value"])
        if "topicPath" in cfg:
            assert cfg["topicPath"] in fields
    assert set(panels["3D!arena"]["topics"]) <= set(fields)
