"""`prl bench lockstep TEAM --agents-per-process K --record`: large teams distributed, against the issue's goals.

One run measures, for each scenario: the bare per-message CPU of this machine (`prl bench zenoh`'s isolated put and
delivery, the median of 3), the in-process model's CPU per cycle (the same team in `prl.experiments.runner`, no
messages), then a recorded lockstep mission with agent hosts: cycles/s, messages per cycle (what the recording
holds), CPU per cycle of every process, resident memory per process and per hosted UAV, and what the recording lost.
The goals are checked on those figures, so every ratio is of numbers taken in the same run.
"""

from __future__ import annotations

import time

import numpy as np

from agent.labels import load_labels
from common.config import load_scenario
from prl.bench.cpu import stat_file
from prl.bench.distributed import bench_router, isolated_message_cpu_us, lockstep_mission, lockstep_scenario_args
from prl.bench.recorder_process import lost_messages, recorded_messages, start_recorder, stop_recorder
from prl.bench.report import report
from prl.experiments.runner import RunBatch
from prl.mission.plan import agent_groups, default_per_process
from prl.runtime.processes import is_agent_process

HOST_BASE_MB, HOST_PER_UAV_MB, MISSION_MB = 100.0, 0.5, 2000.0      # the memory goals
OVERHEAD_FACTOR = 1.5
BARE_REPEATS = 3          # the bare per-message CPU moves 2x between runs on a noisy machine: its median is used


def model_cpu_us(scenario_name: str, cycles: int = 10) -> float:
    """CPU per cycle of the in-process model for one run of the team (world and every UAV's decisions, batched)."""
    scenario = load_scenario(scenario_name)
    team = RunBatch(scenario, load_labels(scenario), [scenario.run.seed], [scenario.learning.td_lambda])
    team.cycle()                        # warm-up
    start = time.process_time()
    for _ in range(cycles):
        team.cycle()
    return 1e6 * (time.process_time() - start) / cycles


def per_message_cpu(p: str, cpu: dict[str, float], hosts: dict[str, list[int]], n: int) -> dict[str, float]:
    """CPU per message each lockstep cycle makes a process handle: the world sends 2N sensors and a state and
    receives 2N commands; a host receives its UAVs' 2 sensors and every UAV's beacon, and sends its UAVs' 2
    commands, beacon and learning."""
    figures = {f"{p}_cpu_per_msg_world_us": cpu["world"] / (4 * n + 1)} if "world" in cpu else {}
    for proc, uavs in hosts.items():
        if proc in cpu:
            figures[f"{p}_cpu_per_msg_{proc}_us"] = cpu[proc] / (5 * len(uavs) + n)
    return figures


def team_figures(name: str, cycles: int, per_process: int | None, record: bool, endpoint: str, folder,
                 router_pid: int, bare_us: float) -> dict[str, float]:
    scenario = load_scenario(name)
    n = scenario.world.n_uavs
    per = per_process or default_per_process(n)
    hosts = agent_groups(list(range(1, n + 1)), per)
    watch = {"router": stat_file(router_pid)}
    rec = None
    if record:
        rec = start_recorder(endpoint, "bench", folder, f"rec-{name}", "normal", lockstep_scenario_args(name, cycles))
        watch["recorder"] = stat_file(rec.pid)
    try:
        result = lockstep_mission(endpoint, folder, cycles, name, watch, per)
    finally:
        if rec is not None:
            stop_recorder(rec, folder / f"rec-{name}.log")
    p = f"{name}_k{per}"
    rate = result["steps"] / result["mission_wall_s"]
    cpu, rss = result["cpu_per_cycle_us"], result["peak_rss_mb"]
    figures = {f"{p}_cycles_per_s": rate, f"{p}_agent_processes": len(hosts)}
    for proc, us in cpu.items():
        if proc != "cores_busy":
            figures[f"{p}_cpu_{proc}_us"] = us
    figures[f"{p}_cores_busy"] = cpu.get("cores_busy", float("nan"))
    for proc, mb in rss.items():
        figures[f"{p}_rss_{proc}_mb"] = mb
    host_rss = [(mb, len(hosts[proc])) for proc, mb in rss.items() if is_agent_process(proc)]
    figures[f"{p}_rss_host_max_mb"] = max(mb for mb, _ in host_rss)
    figures[f"{p}_rss_per_hosted_uav_mb"] = sum(mb for mb, _ in host_rss) / n
    figures[f"{p}_rss_total_mb"] = sum(rss.values())
    figures[f"{p}_memory_goal_met"] = float(all(mb <= HOST_BASE_MB + HOST_PER_UAV_MB * a for mb, a in host_rss)
                                            and figures[f"{p}_rss_total_mb"] <= MISSION_MB)
    model_us = model_cpu_us(name)
    figures[f"{p}_model_cpu_us"] = model_us
    total_us = sum(us for proc, us in cpu.items() if proc != "cores_busy")
    mission_us = total_us - cpu.get("recorder", 0.0)
    figures[f"{p}_cpu_total_us"] = total_us
    figures[f"{p}_cpu_without_recorder_us"] = mission_us
    figures[f"{p}_cpu_over_model"] = total_us / model_us              # the ratios, in this run
    for proc in ("world", "recorder"):
        if proc in cpu:
            figures[f"{p}_{proc}_over_model"] = cpu[proc] / model_us
    figures.update(per_message_cpu(p, cpu, hosts, n))
    if rec is not None:
        messages = recorded_messages(folder / f"rec-{name}")
        per_cycle = messages / result["steps"]
        budget = OVERHEAD_FACTOR * per_cycle * bare_us + model_us
        figures[f"{p}_cpu_per_msg_recorder_us"] = cpu["recorder"] / per_cycle
        figures[f"{p}_cpu_per_msg_router_us"] = cpu["router"] / per_cycle
        figures.update({f"{p}_recorded_messages": messages, f"{p}_recorded_lost": lost_messages(folder / f"rec-{name}"),
                        f"{p}_msgs_per_cycle": per_cycle, f"{p}_overhead_budget_us": budget,
                        f"{p}_cpu_over_budget": total_us / budget,
                        f"{p}_cpu_without_recorder_over_budget": mission_us / budget})
    return figures


def bench_teams(scenarios: list[str], cycles: int, per_process: int | None, record: bool) -> dict[str, float]:
    with bench_router() as router:
        runs = [isolated_message_cpu_us(router.endpoint, router.folder) for _ in range(BARE_REPEATS)]
        iso = {name: float(np.median([r[name] for r in runs])) for name in runs[0]}
        bare = [r["isolated_put_cpu_us"] + r["isolated_delivery_cpu_us"] for r in runs]
        bare_us = float(np.median(bare))
        figures = {**iso, "bare_message_cpu_us": bare_us, "bare_message_cpu_min_us": min(bare),
                   "bare_message_cpu_max_us": max(bare)}
        for name in scenarios:
            figures.update(team_figures(name, cycles, per_process, record, router.endpoint, router.folder,
                                        router.pid, bare_us))
    report("lockstep", "prl bench lockstep with agent hosts: large teams through one router (loopback)", figures,
           {"cycles": cycles, "scenarios": scenarios, "agents_per_process": per_process, "record": record})
    return figures
