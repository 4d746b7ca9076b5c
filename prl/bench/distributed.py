"""`prl bench zenoh` and `prl bench lockstep`: the bare router round trip, and lockstep cycles per second
of a real world + N agent processes, measured in the same run so their ratio is meaningful."""

from __future__ import annotations

import json
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from common.config import load_scenario
from common.keys import uav_spec
from common.zenoh_config import load_config
from common.zenoh_session import direct
from prl.bench.cpu import CpuSampler, stat_file
from prl.bench.report import report
from prl.mission.plan import agent_groups, default_per_process
from prl.runtime.launch import free_port, launch, prl_command, stop_all, wait_alive, wait_router
from prl.runtime.processes import is_agent_process


def _matching(pub: zenoh.Publisher) -> bool:
    """Whether subscribers match `pub` now."""
    return pub.matching_status.matching  # type: ignore[attr-defined]  # zenoh's stub: a bool; it is a MatchingStatus


def round_trip_us(endpoint: str, folder: Path, count: int = 2000, size: int = 400) -> dict[str, float]:
    """Ping-pong through the router with an echo process: p50/p99 in microseconds."""
    echo = launch([sys.executable, "-m", "prl.bench.echo", endpoint, "bench"], folder / "echo.log")
    try:
        wait_alive(endpoint, "bench/alive", echo, folder / "echo.log")
        got = threading.Event()
        with zenoh.open(load_config("client", connect=[endpoint])) as session:
            sub = session.declare_subscriber("bench/pong", direct(lambda _: got.set()))   # as our nodes do
            pub = session.declare_publisher("bench/ping", congestion_control=zenoh.CongestionControl.BLOCK,
                                            express=True)
            payload, rtts = b"x" * size, []
            deadline = time.monotonic() + 10
            while not _matching(pub) and time.monotonic() < deadline:
                time.sleep(0.05)
            for i in range(count + min(200, count)):
                got.clear()
                start = time.perf_counter_ns()
                pub.put(payload)
                if not got.wait(2.0):
                    raise RuntimeError("echo did not answer within 2 s")
                if i >= min(200, count):
                    rtts.append((time.perf_counter_ns() - start) / 1000)
            sub.undeclare()
            pub.undeclare()
    finally:
        stop_all([echo])
    return {"rtt_p50_us": float(np.percentile(rtts, 50)), "rtt_p99_us": float(np.percentile(rtts, 99))}


@dataclass
class Sink:
    """A publisher to an echo process's sink, and a way to ask the echo what it has received."""

    pub: Any
    ask: Callable[[float], tuple[int, float] | None]   # (samples received, echo CPU seconds), None on timeout


@contextmanager
def echo_sink(endpoint: str, folder: Path, prefix: str) -> Iterator[Sink]:
    """An echo process counting what arrives on `{prefix}/sink`, and a BLOCK publisher to it once it matches."""
    echo = launch([sys.executable, "-m", "prl.bench.echo", endpoint, prefix], folder / f"echo-{prefix}.log")
    try:
        wait_alive(endpoint, f"{prefix}/alive", echo, folder / f"echo-{prefix}.log")
        answer: list[bytes] = []
        got = threading.Event()
        with zenoh.open(load_config("client", connect=[endpoint])) as session:

            def on_pong(s: zenoh.Sample) -> None:
                answer.append(s.payload.to_bytes())
                got.set()

            reply = session.declare_subscriber(f"{prefix}/pong", on_pong)
            pub = session.declare_publisher(f"{prefix}/sink", congestion_control=zenoh.CongestionControl.BLOCK)
            deadline = time.monotonic() + 10
            while not _matching(pub) and time.monotonic() < deadline:
                time.sleep(0.05)

            def ask(timeout_s: float) -> tuple[int, float] | None:
                got.clear()
                session.put(f"{prefix}/count", b"?")
                if not got.wait(timeout_s):
                    return None
                count, cpu = answer[-1].split()
                return int(count), float(cpu)

            try:
                yield Sink(pub, ask)
            finally:
                reply.undeclare()
                pub.undeclare()
    finally:
        stop_all([echo])


def one_way_throughput(endpoint: str, folder: Path, count: int, size: int) -> dict[str, float]:
    """`count` puts of `size` bytes with BLOCK congestion control to the echo process: msgs/s and how many arrived."""
    with echo_sink(endpoint, folder, "thr") as sink:
        payload = b"x" * size
        start = time.perf_counter()
        for _ in range(count):
            sink.pub.put(payload)
        elapsed = time.perf_counter() - start
        arrived = 0
        for _ in range(50):    # ask for the count until every put has arrived (bounded: 5 s)
            answer = sink.ask(1.0)
            arrived = answer[0] if answer else arrived
            if arrived >= count:
                break
            time.sleep(0.1)
    return {f"oneway_{size}B_msgs_per_s": count / elapsed, f"oneway_{size}B_lost": count - arrived}


def isolated_message_cpu_us(endpoint: str, folder: Path, count: int = 1000, gap_s: float = 0.001) -> dict[str, float]:
    """CPU per message when messages are `gap_s` apart (lockstep traffic, not a flood): the publishing process's
    (its pacing loop's own cost measured alone and taken off) and the receiving process's."""
    with echo_sink(endpoint, folder, "iso") as sink:
        def paced(put: bool) -> float:
            start = time.process_time()
            for _ in range(count):
                if put:
                    sink.pub.put(b"x" * 300)
                time.sleep(gap_s)
            return time.process_time() - start

        def echo_cpu_s() -> float:
            answer = sink.ask(2.0)
            if answer is None:
                raise RuntimeError("echo did not answer within 2 s")
            return answer[1]

        loop_s = paced(False)
        before = echo_cpu_s()
        with_puts_s = paced(True)
        time.sleep(0.2)
        received_s = echo_cpu_s() - before
    return {"isolated_put_cpu_us": 1e6 * (with_puts_s - loop_s) / count,
            "isolated_delivery_cpu_us": 1e6 * received_s / count}


def sibling_receive_cpu_us(endpoint: str, folder: Path, n: int = 1000, bursts: int = 20) -> dict[str, float]:
    """A receiver's CPU per sample on a wildcard subscription beside `n` publishers of sibling keys, with the keys
    it receives undeclared and declared (`prl.bench.siblings`), bursts of `n` samples on `n` keys as a world's
    phase: what naming a subscription's `expected` keys saves."""
    figures: dict[str, float] = {}
    with zenoh.open(load_config("client", connect=[endpoint])) as session:
        for style in ("undeclared", "declared"):
            prefix, out = f"sib-{style}", folder / f"siblings-{style}.json"
            receiver = launch([sys.executable, "-m", "prl.bench.siblings", endpoint, prefix, str(n), str(bursts), style,
                               str(out)], folder / f"siblings-{style}.log")
            try:
                wait_alive(endpoint, f"{prefix}/alive", receiver, folder / f"siblings-{style}.log")
                pubs = [session.declare_publisher(f"{prefix}/uav/{k}/sensors",
                                                  congestion_control=zenoh.CongestionControl.BLOCK) for k in range(n)]
                deadline = time.monotonic() + 10
                while not all(_matching(pub) for pub in pubs[-1:]) and time.monotonic() < deadline:
                    time.sleep(0.05)
                payload = b"x" * 300
                for _ in range(bursts):
                    for pub in pubs:
                        pub.put(payload)
                    time.sleep(0.01)
                receiver.wait(60)
            finally:
                stop_all([receiver])
            if not out.exists():
                raise RuntimeError(f"siblings receiver ({style}) wrote no result:\n"
                                   f"{(folder / f'siblings-{style}.log').read_text()}")
            result = json.loads(out.read_text())
            if result["received"] != n * bursts:
                raise RuntimeError(f"siblings receiver ({style}) got {result['received']} of {n * bursts} samples")
            figures[f"sibling_receive_{style}_cpu_us"] = result["cpu_us_per_sample"]
    figures["sibling_receive_undeclared_over_declared"] = (figures["sibling_receive_undeclared_cpu_us"]
                                                           / figures["sibling_receive_declared_cpu_us"])
    return figures


def lockstep_scenario_args(scenario: str | None, cycles: int) -> list[str]:
    """The scenario arguments of a benchmark's lockstep mission (every process of it must be given them)."""
    return ([scenario] if scenario else []) + ["--set", "run.clock=lockstep", "--set", "run.test_steps=0",
                                              "--steps", str(cycles)]


def lockstep_mission(endpoint: str, folder: Path, cycles: int, scenario: str | None,
                     watch: dict[str, str] | None = None, per_process: int = 1) -> dict:
    """Run a lockstep mission of `cycles` training cycles with its agents in processes of `per_process` UAVs (one
    per UAV by default): the world's result (steps, wall time, the mean time of each part of a cycle),
    `cpu_per_cycle_us`: each process's CPU per cycle (theirs and those of `watch`, name -> `stat_file`, e.g. the
    router's) and `cores_busy`, from /proc samples in the middle of the mission, and `peak_rss_mb` per process."""
    args = [*lockstep_scenario_args(scenario, cycles), "--run", "bench", "--connect", endpoint]
    out = folder / "lockstep"
    world = launch(prl_command("world", *args, "--out", str(out)), folder / "world.log")
    n = load_scenario(scenario).world.n_uavs
    agents = {name: launch(prl_command("agent", *args, "--uav", uav_spec(uavs)), folder / f"{name}.log")
              for name, uavs in agent_groups(list(range(1, n + 1)), per_process).items()}
    stats = {"world": stat_file(world.pid), **{name: stat_file(a.pid) for name, a in agents.items()}}
    try:
        with CpuSampler({**stats, **(watch or {})}) as sampler:
            world.wait(1800)
            end = time.monotonic()
    finally:
        stop_all([*agents.values(), world])
    result = json.loads((out / "world-result.json").read_text())
    wall = result["mission_wall_s"]
    result["cpu_per_cycle_us"] = sampler.per_cycle_us(end - wall, end, result["steps"] / wall)
    result["peak_rss_mb"] = sampler.peak_rss_mb
    return result


@dataclass
class BenchRouter:
    endpoint: str
    folder: Path          # scratch folder of the benchmark, removed after it
    pid: int


@contextmanager
def bench_router() -> Iterator[BenchRouter]:
    """A router on a free 127.0.0.1 port and a scratch folder for one benchmark."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        router = launch(prl_command("router", "--listen", endpoint), folder / "router.log")
        try:
            wait_router(endpoint, router, folder / "router.log")
            yield BenchRouter(endpoint, folder, router.pid)
        finally:
            stop_all([router])


def async_mission(endpoint: str, folder: Path, cycles: int, time_scale: float, scenario: str | None = None,
                  per_process: int = 1) -> dict:
    """An async mission of `cycles` ticks with its agents in processes of `per_process` UAVs: the world's result,
    with `decisions_per_tick`: each UAV's move decisions the world received per tick."""
    name = scenario or "paper"
    args = ([scenario] if scenario else []) + [
        "--set", "run.clock=async", "--set", f"run.time_scale={time_scale}", "--set", "run.test_steps=0",
        "--steps", str(cycles), "--run", "bench-async", "--connect", endpoint]
    out = folder / f"async-{name}-{time_scale:g}"
    world = launch(prl_command("world", *args, "--out", str(out)), folder / "world.log")
    n = load_scenario(scenario).world.n_uavs
    agents = [launch(prl_command("agent", *args, "--uav", uav_spec(uavs)), folder / f"{proc}.log")
              for proc, uavs in agent_groups(list(range(1, n + 1)), per_process).items()]
    try:
        world.wait(120 + 2 * cycles * 1.2 / time_scale)
    finally:
        stop_all([*agents, world])
    result = json.loads((out / "world-result.json").read_text())
    wall, steps = result["mission_wall_s"], result["steps"]
    rates = result.get("async_decisions_per_s", {})
    result["decisions_per_tick"] = {int(k): rates.get(str(k), 0.0) * wall / steps for k in range(1, n + 1)}
    return result


def bench_async(cycles: int = 600, time_scale: float = 40.0, scenario: str | None = None,
                per_process: int | None = None, fastest: bool = False) -> dict[str, float]:
    """An async mission: the world's tick rate, each agent's sustained decision rate and the sensor-to-command
    latency. With `fastest`: missions at ever shorter ticks (time_scale doubling from `time_scale`) until some UAV
    no longer decides every tick; reports the fastest tick at which every UAV still did (at least 99 % of ticks)."""
    name = scenario or "paper"
    n = load_scenario(scenario).world.n_uavs
    per = per_process or default_per_process(n)
    step_s = load_scenario(scenario).world.step_s
    figures: dict[str, float] = {}
    with bench_router() as router:
        if not fastest:
            result = async_mission(router.endpoint, router.folder, cycles, time_scale, scenario, per)
            figures.update({"async_world_cycles_per_s": result["steps"] / result["mission_wall_s"],
                            "async_min_decisions_per_tick": min(result["decisions_per_tick"].values()),
                            "async_latency_p50_ms": result["async_latency_p50_ms"],
                            "async_latency_p99_ms": result["async_latency_p99_ms"]})
            if n <= 3:
                figures.update({f"async_agent{k}_decisions_per_s": rate
                                for k, rate in result["async_decisions_per_s"].items()})
        scale, kept = time_scale, float("nan")
        while fastest:
            result = async_mission(router.endpoint, router.folder, cycles, scale, scenario, per)
            worst = min(result["decisions_per_tick"].values())
            tick_ms = 1e3 * step_s / scale
            tag = f"async_{name}_tick{tick_ms:.0f}ms"
            figures.update({f"{tag}_world_cycles_per_s": result["steps"] / result["mission_wall_s"],
                            f"{tag}_min_decisions_per_tick": worst,
                            f"{tag}_latency_p50_ms": result["async_latency_p50_ms"],
                            f"{tag}_latency_p99_ms": result["async_latency_p99_ms"]})
            if worst < EVERY_TICK:
                break
            kept = tick_ms
            if scale >= MAX_TIME_SCALE:
                break
            scale *= 2
        if fastest:
            figures[f"async_{name}_fastest_tick_every_uav_decides_ms"] = kept
    report("async", f"prl bench async: {name} ({n} UAVs in processes of {per}), time_scale from {time_scale:g}",
           figures, {"cycles": cycles, "time_scale": time_scale, "scenario": name, "agents_per_process": per,
                     "fastest": fastest})
    return figures


EVERY_TICK = 0.99          # decisions per tick that count as "every tick"
MAX_TIME_SCALE = 1280.0


def bench_zenoh(count: int = 2000, flood: int = 50_000, siblings: int = 1000) -> dict[str, float]:
    """The bare limit of this machine: round trip through the router, one-way throughput at our sizes, and a
    wildcard subscription's receive cost beside `siblings` sibling keys, its keys undeclared and declared."""
    with bench_router() as router:
        endpoint, folder = router.endpoint, router.folder
        figures = round_trip_us(endpoint, folder, count)
        for size in (256, 1024):   # a Sensors message is about 400 bytes, a WorldState about 900
            figures.update(one_way_throughput(endpoint, folder, flood, size))
        figures.update(isolated_message_cpu_us(endpoint, folder, min(count, 1000)))
        figures.update(sibling_receive_cpu_us(endpoint, folder, siblings))
    report("zenoh", "prl bench zenoh: the bare router limit on this machine (loopback)", figures,
           {"round_trips": count, "flood": flood, "siblings": siblings})
    return figures


def cpu_figures(prefix: str, per_cycle: dict[str, float]) -> dict[str, float]:
    """Figures from a mission's CPU per cycle: the world's, the agents' mean and largest, the router's, cores busy."""
    if not per_cycle:
        return {}
    agents = [us for name, us in per_cycle.items() if is_agent_process(name)]
    figures = {f"{prefix}_cpu_world_us": per_cycle["world"], f"{prefix}_cpu_agent_mean_us": float(np.mean(agents)),
               f"{prefix}_cpu_agent_max_us": max(agents), f"{prefix}_cores_busy": per_cycle["cores_busy"]}
    if "router" in per_cycle:
        figures[f"{prefix}_cpu_router_us"] = per_cycle["router"]
    return figures


def bench_distributed(cycles: int = 500, scenarios: list[str] | None = None) -> dict[str, float]:
    """Lockstep cycles/s for each scenario (one agent process per UAV), after the bare round trip."""
    scenarios = scenarios or ["paper"]
    with bench_router() as router:
        figures = round_trip_us(router.endpoint, router.folder)
        for scenario in scenarios:
            n = load_scenario(scenario).world.n_uavs
            result = lockstep_mission(router.endpoint, router.folder, cycles, scenario, {"router": stat_file(router.pid)})
            rate = result["steps"] / result["mission_wall_s"]
            figures[f"lockstep{n}_cycles_per_s"] = rate
            figures[f"lockstep{n}_cycle_us"] = 1e6 / rate
            figures[f"lockstep{n}_cycle_over_rtt"] = 1e6 / rate / figures["rtt_p50_us"]
            for part, us in result["lockstep_phase_us"].items():    # the world's view of where a cycle goes
                figures[f"lockstep{n}_{part}_us"] = us
            figures.update(cpu_figures(f"lockstep{n}", result["cpu_per_cycle_us"]))
    report("lockstep", "prl bench lockstep: world + one agent process per UAV through one router (loopback)",
           figures, {"cycles": cycles, "scenarios": scenarios})
    return figures
