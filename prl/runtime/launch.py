"""Starting and ending `prl` processes, the one way `prl up`, the benchmarks and the tests do it: the command line
of a `prl` subcommand, a free loopback port, a process logging to a file, readiness read from zenoh (a router that
accepts a session, a node's liveliness token), and a stop that ends every process it is given by PID."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import IO, Any

from common.zenoh_config import load_config
from common.zenoh_session import try_open

STOP_TIMEOUT_S = 5.0


def prl_command(*args: str) -> list[str]:
    """The command line of `prl ARGS...` run by this interpreter (no reliance on the console script's PATH)."""
    return [sys.executable, "-m", "prl.cli", *args]


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def launch(argv: list[str], log: IO[bytes] | Path, **popen: Any) -> subprocess.Popen:
    """Start `argv` with stdout and stderr into `log` (a file, or a path to create) and no stdin."""
    out = open(log, "wb") if isinstance(log, Path) else log
    return subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, **popen)


def stop_all(procs: list[subprocess.Popen], timeout_s: float = STOP_TIMEOUT_S) -> None:
    """SIGINT (the nodes' own clean shutdown) to every process still running, newest first; SIGKILL to those
    still running after `timeout_s`."""
    for proc in reversed(procs):
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    for proc in reversed(procs):
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout_s)


def wait_router(endpoint: str, proc: subprocess.Popen, log: Path, timeout_s: float = 15) -> None:
    """Wait until a started router accepts a session (its readiness)."""
    deadline = time.monotonic() + timeout_s
    while (session := try_open(load_config("client", connect=[endpoint]))) is None:
        if proc.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"{log.name} not ready (exit {proc.poll()}):\n{log.read_text()}")
        time.sleep(0.05)
    session.close()


def wait_alive(endpoint: str, token: str, proc: subprocess.Popen, log: Path, timeout_s: float = 20) -> None:
    """Wait until a started process declares its liveliness `token` (its readiness; never read from logs)."""
    deadline = time.monotonic() + timeout_s
    session = try_open(load_config("client", connect=[endpoint]))
    if session is None:
        raise RuntimeError(f"{log.name}: no router at {endpoint}")
    try:
        while not any(r.ok is not None for r in session.liveliness().get(token, timeout=0.2)):
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"{log.name} not ready (exit {proc.poll()}):\n{log.read_text()}")
            time.sleep(0.05)
    finally:
        session.close()
