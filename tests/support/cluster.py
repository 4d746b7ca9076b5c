"""Test helpers for multi-process runs on loopback: free ports, processes reaped by PID even on failure,
and a zenoh client session of the test's own (from the shipped client config, 127.0.0.1 only)."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import time
from contextlib import contextmanager
from pathlib import Path

from common.zenoh_config import load_config
from prl.runtime.launch import free_port, launch, prl_command, stop_all, wait_router

PRL = prl_command()


def mission_args(c: Cluster, run: str, *extra: str) -> list[str]:
    """The arguments every process of a test's mission takes: its run and the test's router."""
    return ["--run", run, "--connect", c.endpoint, *extra]


def free_endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


class Cluster:
    """Processes started by one test; `close` ends every one of them by PID."""

    def __init__(self, folder: Path):
        self.folder = folder
        self.procs: list[tuple[str, subprocess.Popen]] = []
        self.endpoint = free_endpoint()

    def start(self, name: str, *args: str) -> subprocess.Popen:
        proc = launch(prl_command(*args), self.folder / f"{name}.log")
        self.procs.append((name, proc))
        return proc

    def router(self) -> subprocess.Popen:
        """A router, ready once it accepts a session (as the supervisor checks it)."""
        proc = self.start("router", "router", "--listen", self.endpoint)
        wait_router(self.endpoint, proc, self.folder / "router.log")
        return proc

    def log(self, name: str) -> str:
        return (self.folder / f"{name}.log").read_text(errors="replace")

    def wait_for_log(self, name: str, text: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if text in self.log(name):
                return
            time.sleep(0.05)
        raise AssertionError(f"{name}: {text!r} not in its log after {timeout_s} s:\n{self.log(name)[-3000:]}")

    def wait(self, proc: subprocess.Popen, timeout_s: float) -> int:
        try:
            return proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            name = next(n for n, p in self.procs if p is proc)
            raise AssertionError(f"{name} still running after {timeout_s} s:\n{self.log(name)[-3000:]}") from None

    def close(self) -> None:
        stop_all([proc for _, proc in self.procs])


@contextmanager
def cluster(folder: Path):
    c = Cluster(folder)
    try:
        yield c
    finally:
        c.close()


@contextmanager
def client_session(endpoint: str):
    """A zenoh client session of the test process itself."""
    import zenoh

    session = zenoh.open(load_config("client", connect=[endpoint]))
    try:
        yield session
    finally:
        session.close()


# -- `prl up` as a user runs it ------------------------------------------------------------------


def start_up(tmp_path: Path, *args: str) -> tuple[subprocess.Popen, Path]:
    err = tmp_path / "up.err"
    proc = subprocess.Popen([*PRL, "up", "--out", str(tmp_path / "out"), *args], stdout=open(tmp_path / "up.out", "wb"),
                            stderr=open(err, "wb"), stdin=subprocess.DEVNULL)
    return proc, err


def stop_up_after(tmp_path: Path, ckpt: Path, step: int, *args: str) -> None:
    """Run `prl up ARGS` until `ckpt` has reached cycle `step`, then stop it with Ctrl-C (it must exit 0)."""
    proc, err = start_up(tmp_path, *args)
    try:
        wait_until(lambda: checkpoint_step(ckpt) >= step, 60, f"{ckpt.name} past cycle {step}", proc, err)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(30) == 0, err.read_text()[-3000:]
    finally:
        reap(proc)


def wait_until(condition, timeout_s: float, what: str, proc: subprocess.Popen, err: Path) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return
        if proc.poll() is not None:
            break
        time.sleep(0.1)
    raise AssertionError(f"{what} not reached (up exit {proc.poll()}):\n{err.read_text()[-4000:]}")


def world_cycle(path: Path) -> int:
    """The cycle a world checkpoint resumes at (its `next_step`), or -1 while there is none."""
    try:
        return json.loads(path.read_text())["next_step"]
    except (OSError, ValueError, KeyError):
        return -1


def checkpoint_step(path: Path) -> int:
    try:
        return json.loads(path.read_text())["step"]
    except (OSError, ValueError, KeyError):
        return -1


def pids(err: Path, name: str) -> list[int]:
    return [int(p) for p in re.findall(rf"{name} \w+ \([^)]*\) pid=(\d+)", err.read_text())]


def reap(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
        proc.wait(10)


def assert_lost_and_back(summary: dict, lost: set[int], n: int) -> None:
    """The mission's summary says it is incomplete because exactly the UAVs `lost` were lost once each and came
    back (the others decided every cycle, in lockstep, or were never lost, in async)."""
    assert summary["complete"] is False and summary["incomplete"], summary
    for k in range(1, n + 1):
        row = summary["uavs"][str(k)]
        if k in lost:
            assert len(row["lost"]) == 1 and row["lost"][0]["to_cycle"] is not None, (k, row)
            assert row["decided"] < row["of"], (k, row)
        else:
            assert row["lost"] == [], (k, row)
