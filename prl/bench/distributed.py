"""`prl bench zenoh` and `prl bench lockstep`: the bare router round trip, and lockstep cycles per second
of a real world + N agent processes, measured in the same run so their ratio is meaningful."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import zenoh
from rich.console import Console
from rich.table import Table

from common.bus import load_config
from prl.supervisor import free_port

PRL = [sys.executable, "-m", "prl.cli"]


def _start(argv: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen(argv, stdout=open(log, "wb"), stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)


def _wait_ready(log: Path, timeout_s: float = 15) -> None:
    deadline = time.monotonic() + timeout_s
    while "READY" not in log.read_text(errors="replace"):
        if time.monotonic() > deadline:
            raise RuntimeError(f"{log.name} not ready:\n{log.read_text()}")
        time.sleep(0.05)


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)


def round_trip_us(endpoint: str, folder: Path, count: int = 2000, size: int = 256) -> dict[str, float]:
    """Ping-pong through the router with an echo process: p50/p99 in microseconds."""
    echo = _start([sys.executable, "-m", "prl.bench.echo", endpoint, "bench"], folder / "echo.log")
    try:
        _wait_ready(folder / "echo.log")
        got = threading.Event()
        with zenoh.open(load_config("client", connect=[endpoint])) as session:
            sub = session.declare_subscriber("bench/pong", lambda _: got.set())
            pub = session.declare_publisher("bench/ping", congestion_control=zenoh.CongestionControl.BLOCK,
                                            express=True)
            payload, rtts = b"x" * size, []
            deadline = time.monotonic() + 10
            while not pub.matching_status and time.monotonic() < deadline:
                time.sleep(0.05)
            for i in range(count + 200):
                got.clear()
                start = time.perf_counter_ns()
                pub.put(payload)
                if not got.wait(2.0):
                    raise RuntimeError("echo did not answer within 2 s")
                if i >= 200:
                    rtts.append((time.perf_counter_ns() - start) / 1000)
            sub.undeclare()
            pub.undeclare()
    finally:
        _stop([echo])
    return {"rtt_p50_us": float(np.percentile(rtts, 50)), "rtt_p99_us": float(np.percentile(rtts, 99))}


def lockstep_cycles_per_s(endpoint: str, folder: Path, cycles: int, scenario: str | None) -> float:
    """Run a lockstep mission of `cycles` training cycles with every agent as its own process."""
    args = ([scenario] if scenario else []) + ["--set", "run.clock=lockstep", "--set", "run.test_steps=0",
                                              "--steps", str(cycles), "--run", "bench", "--connect", endpoint]
    out = folder / "lockstep"
    world = _start([*PRL, "world", *args, "--out", str(out)], folder / "world.log")
    agents = [_start([*PRL, "agent", *args, "--uav", str(k)], folder / f"agent-{k}.log") for k in (1, 2, 3)]
    try:
        world.wait(600)
    finally:
        _stop(agents + [world])
    result = json.loads((out / "world-result.json").read_text())
    return result["steps"] / result["mission_wall_s"]


def bench_distributed(cycles: int = 500, scenario: str | None = None) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        router = _start([*PRL, "router", "--listen", endpoint], folder / "router.log")
        try:
            _wait_ready(folder / "router.log")
            rtt = round_trip_us(endpoint, folder)
            rate = lockstep_cycles_per_s(endpoint, folder, cycles, scenario)
        finally:
            _stop([router])
    cycle_us = 1e6 / rate
    figures = {**rtt, "lockstep3_cycles_per_s": rate, "lockstep3_cycle_us": cycle_us,
               "lockstep3_cycle_over_rtt": cycle_us / rtt["rtt_p50_us"]}
    table = Table(title="prl bench lockstep: 3 agent processes + world through one router (loopback)")
    table.add_column("figure")
    table.add_column("value", justify="right")
    for name, value in figures.items():
        table.add_row(name, f"{value:,.1f}")
    Console().print(table)
    return figures
