"""The `prl` command line. Every command that runs a scenario takes an optional SCENARIO (a file path
or a built-in name; default: the paper's) and `--set section.field=value` overrides.

Exit status: 0 on success, 2 on bad input (a scenario, calibration, checkpoint, folder or argument that is
broken or belongs to another mission), 1 on a failure while running (e.g. an unreachable router); `prl record`
also exits 3 (stopped at its drain limit) or 4 (a write error stopped the recording).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from common.config import (
    LearningConfig,
    LinkConfig,
    Scenario,
    builtin_names,
    builtin_text,
    field_docs,
    load_scenario,
    parse_override,
    resolve_field,
    toml_value,
)
from common.errors import PrlError, ScenarioError
from prl.runtime.lifecycle import DRAIN_LIMIT_S, MAX_RESTARTS, die_with_parent

DEFAULT_RUN = "default"
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def _scenario_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", nargs="?", default=None, metavar="SCENARIO",
                        help="scenario file or built-in name (default: paper)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE",
                        help="override a scenario field, e.g. --set world.flee_distance=0.4 (repeatable)")


SHORTCUTS = {"seed": ("--seed", "run.seed"), "lam": ("--lambda", "learning.td_lambda"),
             "steps": ("--steps", "run.train_steps"), "clock": ("--clock", "run.clock")}
"""The shortcut options and the scenario fields they are aliases of."""

DISTRIBUTED_ONLY = ("run.clock", "run.time_scale", "run.lockstep_timeout_s", "run.start_timeout_s",
                    "run.checkpoint_every", "link.delay_s", "link.jitter_s")
CALIBRATION_ONLY = ("model.calibration_low_pct", "model.calibration_high_pct", "model.calibration_runs",
                    "model.calibration_steps", "model.calibration_policy", "model.calibration_rounds")
LEARNING = tuple(f"learning.{f.name}" for f in dataclasses.fields(LearningConfig))
LINK = tuple(f"link.{f.name}" for f in dataclasses.fields(LinkConfig))
IGNORED_BY: dict[str, tuple[str, ...]] = {
    "train": DISTRIBUTED_ONLY + CALIBRATION_ONLY,
    "experiment table1": DISTRIBUTED_ONLY + CALIBRATION_ONLY + ("learning.td_lambda",),
    "sweep": DISTRIBUTED_ONLY + CALIBRATION_ONLY + ("learning.td_lambda",),
    "experiment baselines": DISTRIBUTED_ONLY + CALIBRATION_ONLY + ("learning.td_lambda",),
    "bench core": DISTRIBUTED_ONLY + CALIBRATION_ONLY + ("run.seed", "run.train_steps", "run.test_steps"),
    # random-policy rollouts with no learning, for model.calibration_steps cycles, written to --out:
    "calibrate": DISTRIBUTED_ONLY + LEARNING + LINK + ("run.train_steps", "run.test_steps", "model.calibration_file"),
    "calibrate (learned policy)": DISTRIBUTED_ONLY + ("run.test_steps", "model.calibration_file"),
    "experiment calibration": DISTRIBUTED_ONLY + CALIBRATION_ONLY + ("learning.td_lambda", "learning.traces",
                                                                     "model.calibration_file"),
    "up, world, agent and record": CALIBRATION_ONLY,
    "env": DISTRIBUTED_ONLY + CALIBRATION_ONLY,        # prl.env.parallel_env: the in-process world, as prl train
}
"""Fields each kind of command cannot honour: overriding one is refused, never silently ignored."""


def overrides_of(args: argparse.Namespace) -> dict[str, Any]:
    """The `--set` assignments and shortcut options, by `section.field`; the same field given twice with
    different values is refused, naming both."""
    given: dict[str, tuple[Any, str]] = {}

    def put(key: str, value: Any, where: str) -> None:
        field = resolve_field(key)
        if field in given and given[field][0] != value:
            raise ScenarioError(f"{field}: {given[field][1]} and {where} disagree; give it once")
        given[field] = (value, where)

    for assignment in args.overrides:
        put(*parse_override(assignment), f"--set {assignment}")
    for attr, (flag, field) in SHORTCUTS.items():
        value = getattr(args, attr, None)
        if value is not None:
            put(field, value, f"{flag} {value}")
    return {field: value for field, (value, _) in given.items()}


def _at_least_one(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value}: must be at least 1")
    return value


def _load(args: argparse.Namespace, command: str) -> Scenario:
    """The scenario with every override applied; refuses a field `command` cannot honour."""
    overrides = overrides_of(args)
    refuse_ignored(overrides, command)
    return load_scenario(args.scenario, overrides)


def refuse_ignored(overrides: dict[str, Any], command: str, who: str | None = None) -> None:
    """ScenarioError naming the fields (by `section.field`) among `overrides` that `command` cannot honour."""
    ignored = [f for f in overrides if f in IGNORED_BY.get(command, ())]
    if ignored:
        raise ScenarioError(f"{', '.join(ignored)}: {who or f'`prl {command}`'} cannot honour "
                            f"{'this field' if len(ignored) == 1 else 'these fields'}; leave "
                            f"{'it' if len(ignored) == 1 else 'them'} out")


def _mission_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=int, help="alias of --set run.seed=N")
    parser.add_argument("--lambda", dest="lam", type=float, help="alias of --set learning.td_lambda=L")
    parser.add_argument("--steps", type=int, help="alias of --set run.train_steps=N")
    parser.add_argument("--clock", choices=("lockstep", "async"), help="alias of --set run.clock=CLOCK")


def _load_mission(args: argparse.Namespace) -> Scenario:
    return _load(args, "up, world, agent and record")


def _node_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run", default=DEFAULT_RUN, help=f"run id shared by every node (default {DEFAULT_RUN})")
    parser.add_argument("--connect", default=DEFAULT_ENDPOINT, help=f"router endpoint (default {DEFAULT_ENDPOINT})")
    _secure_arg(parser)


def _secure_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--secure", metavar="CERTS", help="secure profile: mutual TLS, login and access control "
                        "with the certificates in CERTS (deploy/zenoh/make_certs.sh); endpoints must be tls/")


def _split_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--split-size", type=_positive, metavar="MB", help="start the recording's next file once "
                        "this one holds MB megabytes (each file complete and indexed on its own)")
    parser.add_argument("--split-duration", type=_positive, metavar="S", help="start the recording's next file "
                        "once this one spans S seconds of mission (log) time")


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive number")
    return value


def _certs(args: argparse.Namespace) -> Path | None:
    return Path(args.secure).resolve() if args.secure else None


def _node_main(name: str, body: Any) -> int:
    """Run a node's main with logging set up and a stop event wired to SIGINT/SIGTERM."""
    from prl.runtime.lifecycle import setup_logging, stop_on_signals

    log = setup_logging(name)
    return body(stop_on_signals(), log)


def cmd_router(args: argparse.Namespace) -> int:
    from common.bus import check_endpoint
    from prl.runtime import router

    certs = _certs(args)
    listen = [check_endpoint(e, certs is not None) for e in (args.listen or [DEFAULT_ENDPOINT])]
    connect = [check_endpoint(e, certs is not None) for e in args.connect]
    return _node_main("router", lambda stop, log: router.main(listen, connect, stop, log, certs))


def cmd_world(args: argparse.Namespace) -> int:
    from common.bus import check_endpoint
    from common.keys import check_run
    from world import node

    scenario = _load_mission(args)
    run, connect = check_run(args.run), check_endpoint(args.connect)
    out = Path(args.out) if args.out else None
    ckpt = Path(args.checkpoint) if args.checkpoint else None
    certs = _certs(args)
    return _node_main("world", lambda stop, log: node.main(scenario, run, connect, out, stop, log, ckpt, certs))


def cmd_agent(args: argparse.Namespace) -> int:
    from agent import node
    from agent.checkpoint import checkpoint_name
    from common.bus import check_endpoint
    from common.keys import check_run, identity_of, parse_uav_ids

    scenario = _load_mission(args)
    uavs = parse_uav_ids(args.uav, scenario.world.n_uavs)
    run, connect = check_run(args.run), check_endpoint(args.connect)
    if args.checkpoint and len(uavs) > 1:
        raise ScenarioError(f"--checkpoint names one file, for one UAV: with --uav {args.uav} give --checkpoint-dir")
    if args.checkpoint:
        ckpts: dict[int, Path | None] = {uavs[0]: Path(args.checkpoint)}
    else:
        folder = Path(args.checkpoint_dir) if args.checkpoint_dir else None
        ckpts = {k: folder / checkpoint_name(k) if folder else None for k in uavs}
    certs = _certs(args)
    return _node_main(identity_of(uavs), lambda stop, log: node.main(
        scenario, run, uavs, connect, ckpts, stop, log, args.decision_delay, certs))


def cmd_up(args: argparse.Namespace) -> int:
    from common.bus import check_endpoint
    from common.keys import check_run, parse_uav_ids
    from prl.mission.folder import claim
    from prl.mission.plan import default_per_process
    from prl.mission.supervisor import Supervisor, UpOptions, default_run_id

    scenario = _load_mission(args)
    overrides = [f"{field}={toml_value(value)}" for field, value in overrides_of(args).items()]
    if args.run:
        check_run(args.run)
    if args.resume and not args.out:
        raise ScenarioError("--resume: give the mission's folder with --out")
    run = args.run or default_run_id(scenario)
    out = Path(args.out or f"logs/runs/{check_run(run)}")
    agents = [] if args.no_agents else parse_uav_ids(args.agents, scenario.world.n_uavs, "--agents") \
        if args.agents else list(range(1, scenario.world.n_uavs + 1))
    per_process = args.agents_per_process or default_per_process(len(agents))
    listen = check_endpoint(args.listen, args.secure) if args.listen else None
    connect = check_endpoint(args.connect, args.secure) if args.connect else None
    links = [check_endpoint(e, args.secure) for e in args.link]
    record_to = Path(args.record_to).resolve() if args.record_to else None
    mission = claim(out, args.run, scenario, args.resume, run, record_to)
    certs = (Path(args.certs) if args.certs else out / "certs").resolve() if args.secure else None
    record = args.record if args.record is not None else not args.no_world
    options = UpOptions(scenario_spec=args.scenario, cli_overrides=overrides, out=out, run=mission.run, listen=listen,
                        connect=connect, agents=agents, agents_per_process=per_process,
                        start_world=not args.no_world, link=links,
                        max_restarts=args.max_restarts, record=record, foxglove_port=args.foxglove, certs=certs,
                        drain_limit_s=args.drain_limit, resumed=mission.resumed,
                        record_to=record_to,
                        split_args=[arg for flag, value in (("--split-size", args.split_size),
                                                            ("--split-duration", args.split_duration))
                                    if value is not None for arg in (flag, str(value))])
    return Supervisor(scenario, options).run()


def cmd_record(args: argparse.Namespace) -> int:
    from common.bus import check_endpoint
    from common.keys import check_run
    from prl.recording import recorder
    from prl.recording.writer import Split

    scenario = _load_mission(args)
    run, connect = check_run(args.run), check_endpoint(args.connect)
    out = Path(args.out)
    live_host = args.foxglove_host if args.foxglove is not None else None
    certs = _certs(args)
    split = Split(round(args.split_size * 1e6) if args.split_size else None,
                  round(args.split_duration * 1e9) if args.split_duration else None)
    return _node_main("recorder", lambda stop, log: recorder.main(scenario, run, connect, out, stop, log,
                                                                  live_host, args.foxglove or 0, certs,
                                                                  args.priority, args.drain_limit, split))


def cmd_inspect(args: argparse.Namespace) -> int:
    from rich.console import Console

    from prl.recording.inspect import inspect_dict, print_inspection
    from prl.recording.reading import read_recordings

    infos = [inspect_dict(c) for c in read_recordings(_recording_files(args.files))]
    if args.json:
        print(json.dumps(infos if len(infos) > 1 else infos[0], indent=2))
    else:
        console = Console(width=max(Console().width, 120))
        for info in infos:
            print_inspection(info, console)
    return 0


def _recording_files(names: list[str]) -> list[Path]:
    """The MCAP files named, a folder standing for every recording in it in the order they were started."""
    from prl.recording.reading import McapFileError, in_start_order

    files: list[Path] = []
    for f in map(Path, names):
        files += in_start_order(list(f.glob("*.mcap"))) if f.is_dir() else [f]
    if not files:
        raise McapFileError(f"{', '.join(names)}: no .mcap files")
    return files


def cmd_recover(args: argparse.Namespace) -> int:
    from prl.recording.reading import recover

    src = Path(args.file)
    dst = Path(args.out) if args.out else src.with_name(src.stem + ".recovered.mcap")
    contents, count = recover(src, dst)
    state = "was complete" if contents.complete else f"was damaged ({contents.stopped_by})"
    print(f"{src} {state}; wrote {count} messages to {dst} and verified it with the indexed reader")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from prl.recording.inspect import plot_file
    from prl.recording.reading import read_recordings

    src = Path(args.file)
    recordings = read_recordings(_recording_files([args.file]))
    for contents in recordings:
        out = Path(args.out) if args.out else (src if src.is_dir() else src.parent) / contents.path.stem
        if args.out and len(recordings) > 1:
            out = out / contents.path.stem
        written = plot_file(contents, out)
        what = f"{contents.path}" + (f" and its {len(contents.parts) - 1} more parts" if contents.parts else "")
        print(f"{what}: wrote " + ", ".join(str(p) for p in written) if written else f"{what}: nothing to plot")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from common.bus import check_endpoint, load_config, open_session
    from common.keys import check_run
    from prl.recording.inspect import replay
    from prl.recording.reading import read_mcap
    from prl.runtime.lifecycle import stop_on_signals

    contents = read_mcap(Path(args.file))
    run, connect = check_run(args.run), check_endpoint(args.connect)
    stop = stop_on_signals()
    session = open_session(load_config("client", connect=[connect]), "replay", stop)
    try:
        sent = replay(contents, session, run, args.speed, stop)
    finally:
        session.close()
    print(f"replayed {sent} messages as run {run}")
    return 0


def cmd_scenarios(args: argparse.Namespace) -> int:
    for name in builtin_names():
        s = load_scenario(name)
        print(f"{name:12s} {s.world.n_uavs} UAVs, {s.world.n_targets} targets, clock {s.run.clock}, "
              f"{s.run.train_steps} training cycles")
    return 0


def cmd_scenario_show(args: argparse.Namespace) -> int:
    if args.name in builtin_names():
        sys.stdout.write(builtin_text(args.name))
    elif Path(args.name).is_file():
        sys.stdout.write(Path(args.name).read_text())
    else:
        raise ScenarioError(f"{args.name}: neither a built-in scenario ({', '.join(builtin_names())}) nor a file")
    return 0


def cmd_messages(args: argparse.Namespace) -> int:
    from rich.console import Console

    from prl.cli.contract import print_contract

    print_contract(Console(width=max(Console().width, 120)))
    return 0


def cmd_scenario_fields(args: argparse.Namespace) -> int:
    for key, doc, default in field_docs():
        print(f"{key:32s} {str(list(default) if isinstance(default, tuple) else default):>24s}  {doc}")
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from prl.experiments.train import run_train
    from prl.runtime.console import progress_bar

    scenario = _load(args, "train")
    r = scenario.run
    out = Path(args.out or f"logs/train/{scenario.name}-seed{r.seed}-lambda{scenario.learning.td_lambda:g}")
    with progress_bar(r.train_steps + r.test_steps, f"train {scenario.name} seed {r.seed}") as advance:
        summary = run_train(scenario, out, advance)
    print(f"average reward: training {summary['avg_reward_train']:.4f}, test {summary['avg_reward_test']:.4f}")
    print(f"wrote {out}/ (summary.json, metrics.csv, checkpoints/, plots)")
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    from agent.labels import INPUTS
    from prl.experiments.calibrate import calibrate, calibration_work, save_calibration
    from prl.runtime.console import progress_bar

    overrides = overrides_of(args)
    scenario = load_scenario(args.scenario, overrides)
    m = scenario.model
    refuse_ignored(overrides, "calibrate" if m.calibration_policy == "random" else "calibrate (learned policy)")
    how = "random-policy runs" if m.calibration_policy == "random" else f"runs, {m.calibration_rounds} on-policy rounds"
    with progress_bar(calibration_work(scenario), f"calibrate {scenario.name} ({m.calibration_runs} {how})") as adv:
        result = calibrate(scenario, adv)
    out = Path(args.out or f"{scenario.name}.calibration.json")
    save_calibration(result, scenario, out)
    for policy, names in INPUTS.items():
        labels = getattr(result.labels, policy)
        print(f"{policy} policy ({result.samples[policy]} samples)")
        for i, name in enumerate(names):
            print(f"  {name}: LOW below a = {labels.a[i]:.6g}, HIGH above b = {labels.b[i]:.6g}")
        print("  cumulative firing share: " + ", ".join(
            f"q{r + 1} {100 * s:.1f}%" for r, s in enumerate(result.firing_share[policy])))
    print(f"wrote {out} (point model.calibration_file at it to use it)")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    import time

    from prl.experiments import sweep
    from prl.runtime.console import progress_bar, stderr

    base = _load(args, "sweep")
    grid = sweep.parse_grid(args.grid)
    refuse_ignored({field: None for field, _ in grid}, "sweep")
    lambdas = _lambdas(args.lambdas)
    cells = sweep.plan_cells(base, grid)          # every value checked before anything runs
    backend = sweep.DaskBackend(args.scheduler) if args.scheduler else sweep.LocalBackend(
        args.workers or sweep.default_workers())
    out = Path(args.out or f"logs/sweeps/{base.name}")
    spec = sweep.SweepSpec(grid, lambdas, args.runs, args.batch or sweep.BATCH_RUNS)
    where = backend.describe()
    stderr.print(f"prl sweep: {len(cells)} cells x {len(lambdas) + 1} columns x {args.runs} runs on {where}; "
                 f"output {out}", soft_wrap=True)
    start = time.perf_counter()
    total = len(cells) * (len(lambdas) + 1) * args.runs
    try:
        with progress_bar(total, f"sweep: cells 0/{len(cells)}") as advance:
            def on_cell(done: int, of: int, label: str) -> None:
                workers = f", {backend.describe()}" if args.scheduler else ""
                advance.describe(f"sweep: cells {done}/{of}, last {label}{workers}")
            records = sweep.run_sweep(cells, spec, out, backend, advance, stderr.print, on_cell)
    except KeyboardInterrupt:
        stderr.print(f"prl sweep: stopped; the finished cells are in {out / 'cells'} and a rerun skips them")
        return 130
    sweep.write_outputs(records, spec, base, out, time.perf_counter() - start, where)
    print((out / "sweep.md").read_text())
    print(f"wrote {out}/ (sweep.md, sweep.csv, sweep.json, plots; cells/)")
    return 0


def _lambdas(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise ScenarioError(f"--lambda {text}: expected numbers such as 0,0.5,0.9") from None
    bad = [v for v in values if not 0.0 <= v <= 1.0]
    if bad or len(set(values)) != len(values):
        raise ScenarioError(f"--lambda {text}: each lambda must be in [0, 1], each once")
    return values


def cmd_calibration_study(args: argparse.Namespace) -> int:
    from prl.experiments.calibration import default_arms, run_calibration_study, total_work

    scenario = _load(args, "experiment calibration")
    jobs = args.jobs or os.cpu_count() or 1
    out = Path(args.out or f"logs/calibration/{scenario.name}")
    with _pool_progress(total_work(scenario, args.runs, default_arms()), "calibration study (run-cycles)") as on_progress:
        data = run_calibration_study(scenario, args.runs, jobs, out, on_progress=on_progress)
    print((out / "calibration.md").read_text())
    print(f"{len(data['arms'])} arms x {args.runs} runs in {data['elapsed_s']:.0f} s on {jobs} processes; wrote {out}/")
    return 0


def cmd_baselines(args: argparse.Namespace) -> int:
    from prl.experiments.baselines import run_baselines, total_work

    scenario = _load(args, "experiment baselines")
    jobs = args.jobs or os.cpu_count() or 1
    out = Path(args.out or f"logs/baselines/{scenario.name}")
    with _pool_progress(total_work(scenario, args.runs), "baselines (run-cycles)") as on_progress:
        data = run_baselines(scenario, args.runs, jobs, out, on_progress)
    print((out / "baselines.md").read_text())
    print(f"{args.runs} runs x {len(data['policies'])} policies in {data['elapsed_s']:.1f} s on {jobs} processes; "
          f"wrote {out}/")
    return 0


@contextlib.contextmanager
def _pool_progress(total: int, description: str) -> Iterator[Callable[[int, int], None]]:
    """A progress bar fed by a worker pool's on_progress(done, total) callback."""
    from prl.runtime.console import progress_bar

    reported = [0]
    with progress_bar(total, description) as advance:
        def on_progress(done: int, _total: int) -> None:
            advance(done - reported[0])
            reported[0] = done
        yield on_progress


def cmd_table1(args: argparse.Namespace) -> int:
    from prl.experiments.table1 import timed_table1, total_work

    scenario = _load(args, "experiment table1")
    jobs = args.jobs or os.cpu_count() or 1
    out = Path(args.out or f"logs/table1/{scenario.name}")
    steps = scenario.run.train_steps
    with _pool_progress(total_work(scenario, args.runs, steps, jobs), "table1 (run-cycles)") as on_progress:
        _, elapsed = timed_table1(scenario, args.runs, steps, jobs, out, on_progress)
    print((out / "table1.md").read_text())
    print(f"{args.runs} runs x 4 columns in {elapsed:.1f} s on {jobs} processes; wrote {out}/")
    return 0


def cmd_bench_core(args: argparse.Namespace) -> int:
    from prl.bench.core import bench_core

    bench_core(_load(args, "bench core"), seconds=args.seconds, batch=args.batch, scaled=tuple(args.scaled))
    return 0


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


def cmd_bench_zenoh(args: argparse.Namespace) -> int:
    from prl.bench.distributed import bench_zenoh

    bench_zenoh(args.round_trips, args.flood)
    return 0


def cmd_bench_async(args: argparse.Namespace) -> int:
    from prl.bench.distributed import bench_async

    if args.scenario:
        load_scenario(args.scenario)
    bench_async(args.cycles, args.time_scale, args.scenario, args.agents_per_process, args.fastest)
    return 0


def cmd_bench_sweep(args: argparse.Namespace) -> int:
    from prl.bench.sweep import bench_sweep

    bench_sweep(runs=args.runs, workers=args.workers, steps=args.steps)
    return 0


def cmd_bench_record(args: argparse.Namespace) -> int:
    from prl.bench.record import bench_record

    bench_record(args.messages, args.cycles, args.repeats, args.priority)
    return 0


def cmd_certs_machine(args: argparse.Namespace) -> int:
    from prl.mission.certs import write_machine

    written = write_machine(Path(args.source), args.nodes, Path(args.to))
    print(f"wrote {len(written)} files into {args.to}: {', '.join(p.name for p in written)}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="prl", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    sub.add_parser("scenarios", help="list the built-in scenarios").set_defaults(fn=cmd_scenarios)
    scen = sub.add_parser("scenario", help="show a scenario or the fields of the format")
    scen_sub = scen.add_subparsers(dest="scenario_command", required=True)
    show = scen_sub.add_parser("show", help="print a scenario as TOML (start a custom file from it)")
    show.add_argument("name", help="built-in name or file")
    show.set_defaults(fn=cmd_scenario_show)
    scen_sub.add_parser("fields", help="every scenario field with its default and doc").set_defaults(
        fn=cmd_scenario_fields)
    sub.add_parser("messages", help="the wire contract: every topic, message type and field with its range").set_defaults(
        fn=cmd_messages)

    train = sub.add_parser("train", help="one training run, then a greedy test, in-process")
    _scenario_args(train)
    train.add_argument("--seed", type=int, help="alias of --set run.seed=N")
    train.add_argument("--lambda", dest="lam", type=float, help="alias of --set learning.td_lambda=L")
    train.add_argument("--steps", type=int, help="alias of --set run.train_steps=N")
    train.add_argument("--out", help="output folder (default logs/train/SCENARIO-seedN-lambdaL)")
    train.set_defaults(fn=cmd_train)

    cal = sub.add_parser("calibrate", help="derive the fuzzy labels from random-policy rollouts")
    _scenario_args(cal)
    cal.add_argument("--out", help="calibration file to write (default SCENARIO.calibration.json)")
    cal.set_defaults(fn=cmd_calibrate)

    exp = sub.add_parser("experiment", help="the paper's experiments")
    exp_sub = exp.add_subparsers(dest="experiment", required=True)
    for name, what, unit, fn in (
            ("table1", "Table 1: before/after learning for lambda 0, 0.5, 0.9", "column", cmd_table1),
            ("baselines", "the learned teams against random, greedy and oracle teams", "policy", cmd_baselines),
            ("calibration", "the learned teams under each label calibration, against the baselines",
             "arm and lambda", cmd_calibration_study)):
        e = exp_sub.add_parser(name, help=what)
        _scenario_args(e)
        e.add_argument("--runs", type=_at_least_one, default=30, help=f"runs per {unit} (default 30)")
        e.add_argument("--seed", type=int, help="alias of --set run.seed=N: the first run's seed")
        e.add_argument("--steps", type=int, help="alias of --set run.train_steps=N: training cycles per run")
        e.add_argument("--jobs", type=_at_least_one, help="worker processes (default: all cores)")
        e.add_argument("--out", help=f"output folder (default logs/{name}/SCENARIO)")
        e.set_defaults(fn=fn)

    sw = sub.add_parser("sweep", help="Table 1 over a grid of scenario fields, locally or on a Dask cluster")
    _scenario_args(sw)
    sw.add_argument("--grid", action="append", required=True, metavar="FIELD=V1,V2,...",
                    help="a scenario field and its values; several --grid make a product")
    sw.add_argument("--lambda", dest="lambdas", default="0,0.5,0.9", help="the lambda columns (default 0,0.5,0.9)")
    sw.add_argument("--runs", type=_at_least_one, default=30, help="runs per column and cell (default 30)")
    sw.add_argument("--out", help="output folder (default logs/sweeps/SCENARIO); a rerun skips finished cells")
    sw.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on this Dask cluster instead of locally")
    sw.add_argument("--workers", type=_at_least_one, help="local worker processes (default: all cores)")
    sw.add_argument("--batch", type=_at_least_one, help="runs per unit of work (default 15)")
    sw.set_defaults(fn=cmd_sweep)

    up = sub.add_parser("up", help="run the whole mission: router, world, agent processes, recorder")
    _scenario_args(up)
    _mission_args(up)
    up.add_argument("--out", help="output folder (default logs/runs/RUN)")
    up.add_argument("--run", help="run id (default SCENARIO-UTCTIME)")
    up.add_argument("--listen", help="endpoint for the router it starts (default a free tcp/127.0.0.1 port)")
    up.add_argument("--connect", help="use this running router instead of starting one")
    up.add_argument("--link", action="append", default=[], help="link the router it starts to another machine's "
                    "router (repeatable)")
    up.add_argument("--agents", help="start only these agents, e.g. 1,2 or 1-150 (the rest run elsewhere)")
    up.add_argument("--agents-per-process", type=_at_least_one, metavar="K",
                    help="UAVs per agent process (an agent host for K > 1); default 1 for teams of up to 10 agents, "
                         "else one host per core")
    up.add_argument("--no-agents", action="store_true", help="start no agents (they run on other machines)")
    up.add_argument("--no-world", action="store_true", help="start no world (it runs on another machine)")
    up.add_argument("--record", dest="record", action="store_true", default=None,
                    help="start the recorder (the default where the world runs)")
    up.add_argument("--no-record", dest="record", action="store_false",
                    help="do not start the recorder (the default with --no-world: the world's machine records)")
    up.add_argument("--resume", action="store_true", help="continue the mission in --out (the world from its "
                    "checkpointed cycle, every agent from its checkpoint); without it a mission is fresh and an "
                    "--out that holds one is refused")
    up.add_argument("--record-to", metavar="DIR", help="folder for the recordings (default: --out)")
    _split_args(up)
    up.add_argument("--drain-limit", type=_positive, default=DRAIN_LIMIT_S, metavar="S",
                    help="seconds a stopping recorder may take to write what it still holds (default 300); it is "
                         "killed sooner only if it records nothing for 10 s")
    up.add_argument("--foxglove", type=int, nargs="?", const=8765, metavar="PORT",
                    help="serve the mission live to Foxglove on ws://127.0.0.1:PORT (default 8765)")
    up.add_argument("--secure", action="store_true", help="the secure profile: mutual TLS on every link, login and "
                    "access control (certificates made in --certs, default OUT/certs, if absent)")
    up.add_argument("--certs", help="certificates folder for --secure (default OUT/certs)")
    up.add_argument("--max-restarts", type=int, default=MAX_RESTARTS, help="restarts of a crashed process before giving up")
    up.set_defaults(fn=cmd_up)

    router = sub.add_parser("router", help="a zenoh router in this process (what `prl up` starts)")
    router.add_argument("--listen", action="append", help=f"endpoint to listen on (default {DEFAULT_ENDPOINT})")
    router.add_argument("--connect", action="append", default=[], help="another machine's router to link to")
    _secure_arg(router)
    router.set_defaults(fn=cmd_router)

    world = sub.add_parser("world", help="the world node: physics, targets, every UAV's sensors")
    _scenario_args(world)
    _mission_args(world)
    _node_args(world)
    world.add_argument("--out", help="folder for world-result.json (average rewards) at the end")
    world.add_argument("--checkpoint", help="world checkpoint: resumed from when it exists, saved every "
                       "run.checkpoint_every cycles")
    world.set_defaults(fn=cmd_world)

    agent = sub.add_parser("agent", help="one UAV's agent node")
    _scenario_args(agent)
    _mission_args(agent)
    _node_args(agent)
    agent.add_argument("--uav", required=True, help="the UAVs this process hosts: an id (3), a range (1-100) or a "
                       "list of both (1,4,7-9), each 1..n_uavs")
    ckpt = agent.add_mutually_exclusive_group()
    ckpt.add_argument("--checkpoint", help="one UAV's checkpoint file: resumed from when it exists, saved "
                      "periodically and on exit")
    ckpt.add_argument("--checkpoint-dir", help="a folder of the hosted UAVs' checkpoints (uav-K.ckpt.json each)")
    agent.add_argument("--decision-delay", type=float, default=0.0, help="seconds to wait before each decision "
                       "(simulates a slow UAV)")
    agent.set_defaults(fn=cmd_agent)

    rec = sub.add_parser("record", help="record every message of a run to MCAP (what `prl up` starts)")
    _scenario_args(rec)
    _mission_args(rec)
    _node_args(rec)
    rec.add_argument("--out", default="logs", help="folder for RUN-UTCTIME.mcap (default logs/)")
    rec.add_argument("--foxglove", type=int, nargs="?", const=8765, metavar="PORT",
                     help="also serve the channels live over the Foxglove WebSocket protocol (default port 8765)")
    rec.add_argument("--foxglove-host", default="127.0.0.1", help="address the live view binds (default 127.0.0.1)")
    _split_args(rec)
    rec.add_argument("--drain-limit", type=_positive, default=DRAIN_LIMIT_S, metavar="S",
                     help="when stopped, write what is still queued for at most S seconds (default 300), then "
                          "finish the file and exit 3 if messages were still coming")
    rec.add_argument("--priority", choices=("idle", "low", "normal"), default="low",
                     help="the CPU priority of the recording thread (zenoh's threads keep theirs): low (default, "
                          "nice 10), idle (Linux SCHED_IDLE: only CPU time nothing else wants) or normal; it queues "
                          "what it cannot write yet, never dropping it")
    rec.set_defaults(fn=cmd_record)

    ins = sub.add_parser("inspect", help="topics, counts, time range, metadata, gaps and rewards of MCAP files")
    ins.add_argument("files", nargs="+", metavar="FILE.mcap", help="files, or folders: all their recordings in order")
    ins.add_argument("--json", action="store_true", help="machine-readable output")
    ins.set_defaults(fn=cmd_inspect)
    recov = sub.add_parser("recover", help="rewrite the readable part of a damaged MCAP into a complete file")
    recov.add_argument("file", metavar="FILE.mcap")
    recov.add_argument("--out", help="output file (default FILE.recovered.mcap)")
    recov.set_defaults(fn=cmd_recover)
    plot = sub.add_parser("plot", help="reward and q-value curves and an arena snapshot from an MCAP file")
    plot.add_argument("file", metavar="FILE.mcap", help="a recording, or a folder: each recording in it (the parts "
                      "of a split recording as one)")
    plot.add_argument("--out", help="folder for the PNG files (default: beside the file)")
    plot.set_defaults(fn=cmd_plot)
    certs = sub.add_parser("certs", help="certificates for the secure profile")
    certs_sub = certs.add_subparsers(dest="certs_command", required=True)
    mach = certs_sub.add_parser("machine", help="one machine's files (its nodes' keys and certificates, ca.pem, the "
                                               "router's users if it runs one; never the CA key) into a new folder")
    mach.add_argument("nodes", nargs="+", metavar="NODE", help="the machine's nodes: world, recorder, supervisor, "
                                                                 "router, agent-K, host-1-150 ...")
    mach.add_argument("--from", dest="source", required=True, help="the certificates folder make_certs.sh wrote")
    mach.add_argument("--to", required=True, help="a new folder to copy to that machine")
    mach.set_defaults(fn=cmd_certs_machine)

    rep = sub.add_parser("replay", help="republish a recording on zenoh under a new run id")
    rep.add_argument("file", metavar="FILE.mcap")
    rep.add_argument("--run", default="replay", help="run id to publish under (default replay)")
    rep.add_argument("--connect", default=DEFAULT_ENDPOINT, help=f"router endpoint (default {DEFAULT_ENDPOINT})")
    rep.add_argument("--speed", type=float, default=1.0, help="playback speed factor; 0 = as fast as possible")
    rep.set_defaults(fn=cmd_replay)

    bench = sub.add_parser("bench", help="benchmarks")
    bench_sub = bench.add_subparsers(dest="bench", required=True)
    core = bench_sub.add_parser("core", help="in-process UAV-decisions per second")
    _scenario_args(core)
    core.add_argument("--seconds", type=float, default=2.0, help="time per measurement")
    core.add_argument("--batch", type=int, default=64, help="runs computed side by side in the batched measurement")
    core.add_argument("--scaled", nargs="*", default=["team10", "team30", "team300", "team1000"], metavar="SCENARIO",
                      help="larger teams measured as one run each (default team10 team30 team300 team1000)")
    core.set_defaults(fn=cmd_bench_core)
    lock = bench_sub.add_parser("lockstep", help="bare router round trip, then lockstep cycles/s with 3 agents")
    lock.add_argument("scenarios", nargs="*", metavar="SCENARIO", help="scenarios to run (default paper; "
                      "e.g. paper team10 team30 for 3, 10 and 30 agent processes)")
    lock.add_argument("--cycles", type=int, default=500, help="lockstep cycles to run")
    lock.add_argument("--agents-per-process", type=_at_least_one, metavar="K",
                      help="agent hosts of K UAVs (default with --record: prl up's choice), measured against the "
                           "large-team goals: messages, CPU and memory per process, the bare per-message CPU")
    lock.add_argument("--record", action="store_true", help="record the mission (messages per cycle, nothing lost)")
    lock.set_defaults(fn=cmd_bench_lockstep)
    ab = bench_sub.add_parser("async", help="async decision rate per agent and sensor-to-command latency p50/p99")
    ab.add_argument("--cycles", type=int, default=600)
    ab.add_argument("scenario", nargs="?", metavar="SCENARIO", help="the team (default paper)")
    ab.add_argument("--time-scale", type=float, default=40.0, help="simulated seconds per wall second")
    ab.add_argument("--agents-per-process", type=_at_least_one, metavar="K", help="agent hosts of K UAVs "
                    "(default prl up's choice)")
    ab.add_argument("--fastest", action="store_true", help="double the time scale until some UAV no longer "
                    "decides every tick; report the fastest tick at which every one still does")
    ab.set_defaults(fn=cmd_bench_async)
    zb = bench_sub.add_parser("zenoh", help="bare router round trip p50/p99 and one-way throughput")
    zb.add_argument("--round-trips", type=int, default=2000)
    zb.add_argument("--flood", type=int, default=50_000, help="messages per one-way throughput measurement")
    zb.set_defaults(fn=cmd_bench_zenoh)
    recb = bench_sub.add_parser("record", help="recorder throughput without loss, lockstep slowdown with recording")
    recb.add_argument("--messages", type=int, default=50_000, help="messages in the flood")
    recb.add_argument("--cycles", type=int, default=500, help="lockstep cycles with and without the recorder")
    recb.add_argument("--repeats", type=int, default=3, help="pairs of lockstep runs without and with the recorder")
    recb.add_argument("--priority", choices=("idle", "low", "normal"), default="low", help="the recorder's priority")
    recb.set_defaults(fn=cmd_bench_record)
    swb = bench_sub.add_parser("sweep", help="a 2 x 2-cell sweep on local workers and on a 2-worker local Dask cluster")
    swb.add_argument("--runs", type=_at_least_one, default=8, help="runs per column and cell (default 8)")
    swb.add_argument("--workers", type=_at_least_one, default=2, help="workers of each backend (default 2)")
    swb.add_argument("--steps", type=_at_least_one, help="training cycles (default the paper's; the test is half)")
    swb.set_defaults(fn=cmd_bench_sweep)
    return parser


def main(argv: list[str] | None = None) -> int:
    die_with_parent()
    args = build_parser().parse_args(argv)
    try:
        return args.fn(args)
    except PrlError as exc:
        print(f"prl: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("prl: interrupted", file=sys.stderr)
        return 130

