"""A recorder process for benchmarks: started and ready, stopped with its file finished, and what it lost."""

from __future__ import annotations

import json
import signal
import subprocess
from pathlib import Path

from common import keys
from prl.recording.reading import read_mcap
from prl.runtime.launch import launch, prl_command, wait_alive


def start_recorder(endpoint: str, run: str, folder: Path, name: str, priority: str,
                   scenario_args: list[str] | None = None) -> subprocess.Popen:
    log = folder / f"{name}.log"
    proc = launch(prl_command("record", *(scenario_args or []), "--run", run, "--connect", endpoint, "--out",
                               str(folder / name), "--priority", priority), log)
    wait_alive(endpoint, keys.alive(run, "recorder", 0), proc, log)
    return proc


def stop_recorder(rec: subprocess.Popen, log: Path) -> None:
    """Stop a recorder and make sure it finished its file (a refusal or a failure would make the figures lie)."""
    rec.send_signal(signal.SIGINT)
    if rec.wait(120) != 0:
        raise RuntimeError(f"the recorder exited with {rec.returncode}:\n{log.read_text()[-2000:]}")


def _counts(folder: Path) -> list[dict]:
    contents = read_mcap(next(folder.glob("*.mcap")))
    return [json.loads(v) for v in contents.metadata_named("prl.counts").values()]


def lost_messages(folder: Path) -> int:
    """Messages the publishers reported sending that a stopped recorder's MCAP file does not hold."""
    return sum(max((row["reported"] or 0) - row["recorded"], 0) + len(row["gaps"]) for row in _counts(folder))


def recorded_messages(folder: Path) -> int:
    """Messages a stopped recorder's MCAP file holds."""
    return sum(row["recorded"] for row in _counts(folder))
