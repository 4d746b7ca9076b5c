"""`prl bench core|lockstep|async|zenoh|bundle|record|sweep|env`: the benchmarks, each printing its figures (ratios measured
in the same run where they can be)."""

from __future__ import annotations

import argparse
from typing import Any

from common.config import load_scenario
from common.scope import Runner
from prl.cli.args import at_least_one, load, scenario_args


def add_commands(sub: Any) -> None:
    bench = sub.add_parser("bench", help="benchmarks")
    bench_sub = bench.add_subparsers(dest="bench", required=True)
    for add in (add_core, add_lockstep, add_async, add_zenoh, add_bundle, add_record, add_sweep, add_env):
        add(bench_sub)


def add_core(sub: Any) -> None:
    core = sub.add_parser("core", help="in-process UAV-decisions per second")
    scenario_args(core)
    core.add_argument("--seconds", type=float, default=2.0, help="time per measurement")
    core.add_argument("--batch", type=int, default=64, help="runs computed side by side in the batched measurement")
    core.add_argument("--scaled", nargs="*", default=["team10", "team30", "team300", "team1000"], metavar="SCENARIO",
                      help="larger teams measured as one run each (default team10 team30 team300 team1000)")
    core.set_defaults(fn=cmd_bench_core)


def cmd_bench_core(args: argparse.Namespace) -> int:
    from prl.bench.core import bench_core

    bench_core(load(args, Runner.BENCH_CORE), seconds=args.seconds, batch=args.batch, scaled=tuple(args.scaled))
    return 0


def add_lockstep(sub: Any) -> None:
    lock = sub.add_parser("lockstep", help="bare router round trip, then lockstep cycles/s with 3 agents")
    lock.add_argument("scenarios", nargs="*", metavar="SCENARIO", help="scenarios to run (default paper; "
                      "e.g. paper team10 team30 for 3, 10 and 30 agent processes)")
    lock.add_argument("--cycles", type=int, default=500, help="lockstep cycles to run")
    lock.add_argument("--agents-per-process", type=at_least_one, metavar="K",
                      help="agent hosts of K UAVs (default with --record: prl up's choice), measured against the "
                           "large-team goals: messages, CPU and memory per process, the bare per-message CPU")
    lock.add_argument("--record", action="store_true", help="record the mission (messages per cycle, nothing lost)")
    lock.set_defaults(fn=cmd_bench_lockstep)


def cmd_bench_lockstep(args: argparse.Namespace) -> int:
    from prl.bench.distributed import bench_distributed
    from prl.bench.teams import bench_teams

    for name in args.scenarios:
        load_scenario(name)               # a wrong name is refused before anything starts
    if args.agents_per_process or args.record:
        bench_teams(args.scenarios or ["paper"], args.cycles, args.agents_per_process, args.record)
    else:
        bench_distributed(args.cycles, args.scenarios or None)
    return 0


def add_async(sub: Any) -> None:
    ab = sub.add_parser("async", help="async decision rate per agent and sensor-to-command latency p50/p99")
    ab.add_argument("--cycles", type=int, default=600)
    ab.add_argument("scenario", nargs="?", metavar="SCENARIO", help="the team (default paper)")
    ab.add_argument("--time-scale", type=float, default=40.0, help="simulated seconds per wall second")
    ab.add_argument("--agents-per-process", type=at_least_one, metavar="K", help="agent hosts of K UAVs "
                    "(default prl up's choice)")
    ab.add_argument("--fastest", action="store_true", help="double the time scale until some UAV no longer "
                    "decides every tick; report the fastest tick at which every one still does")
    ab.set_defaults(fn=cmd_bench_async)


def cmd_bench_async(args: argparse.Namespace) -> int:
    from prl.bench.distributed import bench_async

    if args.scenario:
        load_scenario(args.scenario)
    bench_async(args.cycles, args.time_scale, args.scenario, args.agents_per_process, args.fastest)
    return 0


def add_zenoh(sub: Any) -> None:
    zb = sub.add_parser("zenoh", help="bare router round trip p50/p99, one-way throughput, receive cost beside sibling keys")
    zb.add_argument("--round-trips", type=int, default=2000)
    zb.add_argument("--flood", type=int, default=50_000, help="messages per one-way throughput measurement")
    zb.add_argument("--siblings", type=int, default=1000,
                    help="sibling keys beside a wildcard subscription (the receive cost of undeclared keys)")
    zb.set_defaults(fn=cmd_bench_zenoh)


def cmd_bench_zenoh(args: argparse.Namespace) -> int:
    from prl.bench.distributed import bench_zenoh

    bench_zenoh(args.round_trips, args.flood, args.siblings)
    return 0


def add_bundle(sub: Any) -> None:
    bb = sub.add_parser("bundle", help="one phase of a host's Sensors sent per UAV and as one bundle: sender, router "
                        "and receiver CPU")
    bb.add_argument("scenario", nargs="?", default="team1000", metavar="SCENARIO", help="the team (default team1000)")
    bb.add_argument("--uavs", type=at_least_one, help="UAVs per phase (default half the team: one of two hosts)")
    bb.add_argument("--bursts", type=at_least_one, default=30, help="phases sent each way")
    bb.set_defaults(fn=cmd_bench_bundle)


def cmd_bench_bundle(args: argparse.Namespace) -> int:
    from prl.bench.bundle import bench_bundle

    bench_bundle(load_scenario(args.scenario).name, args.uavs, args.bursts)
    return 0


def add_record(sub: Any) -> None:
    recb = sub.add_parser("record", help="recorder throughput without loss, lockstep slowdown with recording")
    recb.add_argument("--messages", type=int, default=50_000, help="messages in the flood")
    recb.add_argument("--cycles", type=int, default=500, help="lockstep cycles with and without the recorder")
    recb.add_argument("--repeats", type=int, default=3, help="pairs of lockstep runs without and with the recorder")
    recb.add_argument("--priority", choices=("idle", "low", "normal"), default="low", help="the recorder's priority")
    recb.set_defaults(fn=cmd_bench_record)


def cmd_bench_record(args: argparse.Namespace) -> int:
    from prl.bench.record import bench_record

    bench_record(args.messages, args.cycles, args.repeats, args.priority)
    return 0


def add_sweep(sub: Any) -> None:
    swb = sub.add_parser("sweep", help="a 2 x 2-cell sweep on local workers and on a 2-worker local Dask cluster")
    swb.add_argument("--runs", type=at_least_one, default=8, help="runs per column and cell (default 8)")
    swb.add_argument("--workers", type=at_least_one, default=2, help="workers of each backend (default 2)")
    swb.add_argument("--steps", type=at_least_one, help="training cycles (default the paper's; the test is half)")
    swb.set_defaults(fn=cmd_bench_sweep)


def cmd_bench_sweep(args: argparse.Namespace) -> int:
    from prl.bench.sweep import bench_sweep

    bench_sweep(runs=args.runs, workers=args.workers, steps=args.steps)
    return 0


def add_env(sub: Any) -> None:
    envb = sub.add_parser("env", help="prl.env steps/s (one env, one per core, PettingZoo's performance_benchmark) and "
                          "each built-in policy's decisions/s, alone and in an agent host")
    envb.add_argument("scenario", nargs="?", default="paper", metavar="SCENARIO", help="the env's scenario (default paper)")
    envb.add_argument("--seconds", type=float, default=2.0, help="time per steps/s and decisions/s measurement")
    envb.add_argument("--team", default="team30", metavar="SCENARIO", help="the team the policies decide for "
                      "(default team30)")
    envb.add_argument("--cycles", type=at_least_one, default=100, help="lockstep cycles of each host measurement")
    envb.add_argument("--workers", type=at_least_one, help="env worker processes (default: one per core)")
    envb.set_defaults(fn=cmd_bench_env)


def cmd_bench_env(args: argparse.Namespace) -> int:
    from prl.bench.env import bench_env

    load_scenario(args.scenario)
    load_scenario(args.team)
    bench_env(args.scenario, args.seconds, args.team, args.cycles, args.workers)
    return 0
