"""Long missions: a recording split into files that are each complete and indexed (`--split-size`,
`--split-duration`), read back as one mission; and a full disk, which stops the recording with one clear
error while the mission and its learning go on."""

from __future__ import annotations

import json
import os
import subprocess

import pytest
from mcap.reader import make_reader

from prl.recording.reading import read_mcap
from tests.support.cluster import PRL, reap, start_up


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
    """A 512 KiB tmpfs the test mounts and unmounts itself."""
    if os.geteuid() != 0:
        pytest.skip("needs root to mount a tmpfs")
    disk = tmp_path / "small-disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=512k", "tmpfs", str(disk)], capture_output=True,
                             text=True, timeout=30)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {mounted.stderr.strip()}")
    try:
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True, timeout=30)


def test_a_full_disk_stops_the_recording_clearly_and_the_mission_goes_on(tmp_path, small_disk):
    proc, err = start_up(tmp_path, "--clock", "lockstep", "--steps", "800", "--set", "run.test_steps=20",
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
    assert summary["train_steps"] == 800 and set(summary["q"]) == {"1", "2", "3"}
    log = (tmp_path / "out" / "logs" / "recorder.log").read_text()
    assert log.count("cannot write") == 1 and "No space left on device" in log, log[-3000:]
    (recording,) = small_disk.glob("*.mcap")
    fixed = subprocess.run([*PRL, "recover", str(recording), "--out", str(tmp_path / "fixed.mcap")],
                           capture_output=True, text=True, timeout=120)
    assert fixed.returncode == 0 and "verified" in fixed.stdout, fixed.stderr
    assert len(read_mcap(tmp_path / "fixed.mcap").messages) > 1000
