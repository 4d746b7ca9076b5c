"""Long missions: a recording split into files that are each complete and indexed (`--split-size`,
`--split-duration`), read back as one mission; and a full disk, which stops the recording with one clear
error while the mission and its learning go on."""

from __future__ import annotations

import json
import os
import subprocess

import pytest
from cluster import PRL, reap, start_up
from mcap.reader import make_reader

from prl.recording.reading import Recording, open_recordings, read_mcap
from prl.recording.writer import McapSequence, Split


def test_a_sequence_split_by_log_time_reads_back_as_one_recording(tmp_path):
    seq = McapSequence(tmp_path / "rec.mcap", split=Split(max_log_ns=10))
    seq.add_metadata("prl.run", {"run": "r1"})
    for t in range(30):
        seq.write(f"/topic/{t % 2}", "prl.X", b"{}", {"t": t}, log_time=t, publish_time=t)
    seq.finish({"prl.counts": {"/topic/0": "15"}})
    assert [p.name for p in seq.paths] == ["rec.mcap", "rec.part2.mcap", "rec.part3.mcap"]
    for i, path in enumerate(seq.paths):
        part = read_mcap(path)
        assert part.complete and len(part.messages) == 10
        assert part.metadata_named("prl.run") == {"run": "r1"}
        assert part.metadata_named("prl.split") == {"recording": "rec", "part": str(i + 1)}
        assert ("prl.counts" in {m.name for m in part.metadata}) == (i == 2)   # the counts close the recording
    from prl.recording.reading import recover
    recover(seq.paths[1], tmp_path / "rec.part2.recovered.mcap")        # a copy of part 2: counted once
    (joined,) = open_recordings([*reversed(seq.paths), tmp_path / "rec.part2.recovered.mcap"])
    messages = list(joined.iter_messages())
    assert joined.complete and len(joined.parts) == 3
    assert [json.loads(m.data)["t"] for m in messages] == list(range(30))
    assert [joined.topic(m) for m in messages] == [f"/topic/{t % 2}" for t in range(30)]


def _as_written(path) -> list[tuple[str, int, int, bytes]]:
    """(topic, log time, sequence, data) of every message of a complete file, by mcap's indexed reader."""
    with open(path, "rb") as f:
        return [(ch.topic, m.log_time, m.sequence, m.data) for _, ch, m in make_reader(f).iter_messages(
            log_time_order=False)]


def test_the_streaming_reader_reads_split_and_damaged_recordings_as_written(tmp_path):
    """One message at a time, the parts of a split recording read as one (channels renumbered by topic, each
    message once, in part order), a truncated file up to its last complete chunk and a file with a flipped byte
    up to the chunk it spoiled, each saying why it stopped as `read_mcap` always has; `read_mcap` holds the same."""
    import numpy as np

    rng = np.random.default_rng(0)
    payloads = [json.dumps({"t": t, "pad": rng.bytes(300).hex()}).encode() for t in range(3000)]
    seq = McapSequence(tmp_path / "rec.mcap", split=Split(max_log_ns=1000))
    whole = McapSequence(tmp_path / "whole" / "rec.mcap")
    for t, data in enumerate(payloads):
        for s in (seq, whole):
            s.write(f"/topic/{t % 3}", f"prl.X{t % 3 // 2}", b"{}", data, log_time=t, publish_time=t)
    seq.finish({})
    whole.finish({})
    assert len(seq.paths) == 3           # parts 2 and 3 begin on /topic/1 and /topic/2: their channel ids differ
    (joined,) = open_recordings(seq.paths)
    streamed = [(joined.topic(m), m.log_time, m.sequence, m.data) for m in joined.iter_messages()]
    assert streamed == [row for path in seq.paths for row in _as_written(path)]
    assert joined.complete and joined.stopped_by is None and len(joined.parts) == len(seq.paths)
    assert [s.name for s in joined.schemas.values()] == ["prl.X0", "prl.X1"]

    written, data = _as_written(whole.paths[0]), whole.paths[0].read_bytes()
    with open(whole.paths[0], "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) >= 6
    cut, flipped = tmp_path / "cut.mcap", bytearray(data)
    cut.write_bytes(data[:chunks[-2].chunk_start_offset + chunks[-2].chunk_length // 2])   # in the last but one
    flipped[chunks[1].chunk_start_offset + chunks[1].chunk_length // 2] ^= 0xFF             # in the second
    (tmp_path / "flipped.mcap").write_bytes(bytes(flipped))
    for path, last_chunk, stopped_by in ((cut, chunks[-3], "EndOfFile: "),
                                         (tmp_path / "flipped.mcap", chunks[0], "CRCValidationError")):
        recording = Recording(path)
        streamed = [(recording.topic(m), m.log_time, m.sequence, m.data) for m in recording.iter_messages()]
        assert streamed == [row for row in written if row[1] <= last_chunk.message_end_time]
        assert not recording.complete and recording.stopped_by.startswith(stopped_by), recording.stopped_by
        held = read_mcap(path)
        assert [(held.topic(m), m.log_time, m.sequence, m.data) for m in held.messages] == streamed
        assert held.stopped_by == recording.stopped_by
    from prl.recording.reading import recover
    recover(cut, tmp_path / "cut.recovered.mcap")        # over 1 MB: its metadata follows a chunk, found by its index
    (copy,) = open_recordings([cut, tmp_path / "cut.recovered.mcap"])
    assert copy.path == tmp_path / "cut.recovered.mcap"   # a damaged part is read from its complete copy
    assert [m.log_time for m in copy.iter_messages()] == [m.log_time for m in Recording(cut).iter_messages()]


@pytest.mark.processes
def test_a_mission_recorded_in_parts_is_counted_once_by_inspect_and_plot(tmp_path):
    proc, err = start_up(tmp_path, "--clock", "lockstep", "--steps", "300", "--set", "run.test_steps=20",
                         "--split-size", "0.2")
    try:
        assert proc.wait(120) == 0, err.read_text()[-3000:]
    finally:
        reap(proc)
    out = tmp_path / "out"
    files = sorted(out.glob("*.mcap"))
    assert len(files) >= 3, files
    total = 0
    for path in files:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()          # complete and indexed on its own
        assert summary.statistics.message_count > 0 and summary.chunk_indexes
        part = read_mcap(path)
        assert part.metadata_named("prl.run")["scenario_fingerprint"] and part.attachments
        total += len(part.messages)
    result = subprocess.run([*PRL, "inspect", str(out), "--json"], capture_output=True, text=True, timeout=120)
    info = json.loads(result.stdout)
    assert isinstance(info, dict) and info["complete"] and len(info["parts"]) == len(files)
    assert info["messages"] == total
    assert info["counts"] and not info["gaps"]
    assert all(row["reported"] == row["recorded"] for row in info["counts"].values()), info["counts"]
    assert info["rewards"]["1"]["train_cycles"] == 300 and info["rewards"]["1"]["test_cycles"] == 20
    plotted = subprocess.run([*PRL, "plot", str(out), "--out", str(tmp_path / "plots")], capture_output=True,
                             text=True, timeout=120)
    assert plotted.returncode == 0, plotted.stderr
    assert (tmp_path / "plots" / "reward.png").stat().st_size > 1000


@pytest.fixture
def small_disk(tmp_path):
    """A 1 MB tmpfs the test mounts and unmounts itself."""
    if os.geteuid() != 0:
        pytest.skip("needs root to mount a tmpfs")
    disk = tmp_path / "small-disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(disk)], capture_output=True,
                             text=True, timeout=30)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {mounted.stderr.strip()}")
    try:
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True, timeout=30)


@pytest.mark.processes
def test_a_full_disk_stops_the_recording_clearly_and_the_mission_goes_on(tmp_path, small_disk):
    proc, err = start_up(tmp_path, "--clock", "lockstep", "--steps", "1500", "--set", "run.test_steps=20",
                         "--record-to", str(small_disk))
    try:
        code = proc.wait(180)
    finally:
        reap(proc)
    text = " ".join(err.read_text().split())
    assert code == 1, text[-3000:]
    assert "recorder: write error ENOSPC: No space left on device; the recording stopped, the mission goes on" in text
    assert "the recording is incomplete" in text
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())      # learning was not lost
    assert summary["train_steps"] == 1500 and set(summary["q"]) == {"1", "2", "3"}
    log = (tmp_path / "out" / "logs" / "recorder.log").read_text()
    assert log.count("cannot write") == 1 and "No space left on device" in log, log[-3000:]
    (recording,) = small_disk.glob("*.mcap")
    fixed = subprocess.run([*PRL, "recover", str(recording), "--out", str(tmp_path / "fixed.mcap")],
                           capture_output=True, text=True, timeout=120)
    assert fixed.returncode == 0 and "verified" in fixed.stdout, fixed.stderr
    assert len(read_mcap(tmp_path / "fixed.mcap").messages) > 1000
