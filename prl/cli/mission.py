"""The mission's commands: `prl up` (everything, supervised), and the processes it starts, each runnable alone on
another machine: `prl router`, `prl world`, `prl agent`, `prl record`; `prl certs machine` for the secure profile."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

from common.errors import ScenarioError
from common.scope import Runner
from common.zenoh_config import DEFAULT_ENDPOINT
from prl.cli.args import (
    at_least_one,
    certs_of,
    load,
    mission_args,
    overrides_of,
    positive,
    secure_arg,
    split_args,
    split_of,
)
from prl.runtime.lifecycle import DRAIN_LIMIT_S, MAX_RESTARTS


def add_commands(sub: Any) -> None:
    for add in (add_up, add_router, add_world, add_agent, add_record, add_certs):
        add(sub)


def _node_main(name: str, body: Any) -> int:
    """Run a node's main with logging set up, a stop event wired to SIGINT/SIGTERM and the nodes' GC thresholds."""
    from prl.runtime.lifecycle import setup_logging, stop_on_signals, tune_gc

    tune_gc()
    log = setup_logging(name)
    return body(stop_on_signals(), log)


def add_up(sub: Any) -> None:
    up = sub.add_parser("up", help="run the whole mission: router, world, agent processes, recorder")
    mission_args(up, node=False, policy_state=True)
    up.add_argument("--out", help="output folder (default logs/runs/RUN)")
    up.add_argument("--run", help="run id (default SCENARIO-UTCTIME)")
    up.add_argument("--listen", help="endpoint for the router it starts (default a free tcp/127.0.0.1 port)")
    up.add_argument("--connect", help="use this running router instead of starting one")
    up.add_argument("--link", action="append", default=[], help="link the router it starts to another machine's "
                    "router (repeatable)")
    up.add_argument("--agents", help="start only these agents, e.g. 1,2 or 1-150 (the rest run elsewhere)")
    up.add_argument("--agents-per-process", type=at_least_one, metavar="K",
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
    split_args(up)
    up.add_argument("--drain-limit", type=positive, default=DRAIN_LIMIT_S, metavar="S",
                    help="seconds a stopping recorder may take to write what it still holds (default 300); it is "
                         "killed sooner only if it records nothing for 10 s")
    up.add_argument("--foxglove", type=int, nargs="?", const=8765, metavar="PORT",
                    help="serve the mission live to Foxglove on ws://127.0.0.1:PORT (default 8765)")
    up.add_argument("--secure", action="store_true", help="the secure profile: mutual TLS on every link, login and "
                    "access control (certificates made in --certs, default OUT/certs, if absent)")
    up.add_argument("--certs", help="certificates folder for --secure (default OUT/certs)")
    up.add_argument("--max-restarts", type=int, default=MAX_RESTARTS, help="restarts of a crashed process before giving up")
    up.add_argument("--deploy", metavar="FILE", help="a mission across machines from one deployment file (TOML: the "
                    "machines, their routers and links, who runs the world and the recorder, which UAVs each "
                    "carries); with --machine NAME, start that machine's part")
    up.add_argument("--machine", metavar="NAME", help="with --deploy: the machine of the file this command runs")
    up.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="with --deploy and no --machine: run every "
                    "machine's part on the Dask worker named after it (`dask worker ADDRESS --name NAME`)")
    up.add_argument("--json", action="store_true", help="with --dry-run: the plan as JSON")
    up.add_argument("--dry-run", action="store_true", help="print the plan (processes, their commands, endpoints, "
                    "output and record folders) and start nothing")
    up.set_defaults(fn=cmd_up)


def cmd_up(args: argparse.Namespace) -> int:
    from agent.policies import check_team
    from common.keys import check_run, parse_uav_ids
    from common.zenoh_config import check_endpoint
    from prl.mission.folder import claim
    from prl.mission.options import UpOptions
    from prl.mission.plan import default_per_process
    from prl.mission.supervisor import Supervisor, default_run_id

    scenario = load(args, Runner.MISSION)
    deployment = _deployment(args, scenario.world.n_uavs)
    overrides = overrides_of(args)
    if deployment is not None and args.scheduler is not None:
        return _up_everywhere(args, deployment, overrides)
    if deployment is not None:            # its fingerprint is every process's: another file's machine is refused
        overrides["run.deployment"] = deployment.fingerprint
        scenario = scenario.replace(**{"run.deployment": deployment.fingerprint})
    if args.run:
        check_run(args.run)
    if args.resume and not args.out:
        raise ScenarioError("--resume: give the mission's folder with --out")
    run = deployment.run if deployment is not None else args.run or default_run_id(scenario)
    out = Path(args.out or f"logs/runs/{check_run(run)}")
    agents = [] if args.no_agents else parse_uav_ids(args.agents, scenario.world.n_uavs, "--agents") \
        if args.agents else list(range(1, scenario.world.n_uavs + 1))
    record_to = Path(args.record_to).resolve() if args.record_to else None
    options = UpOptions(
        scenario_spec=args.scenario, overrides=overrides, out=out, run=run,
        listen=check_endpoint(args.listen, args.secure) if args.listen else None,
        connect=check_endpoint(args.connect, args.secure) if args.connect else None,
        agents=agents, agents_per_process=args.agents_per_process or default_per_process(len(agents)),
        start_world=not args.no_world, link=[check_endpoint(e, args.secure) for e in args.link],
        max_restarts=args.max_restarts, record=args.record if args.record is not None else not args.no_world,
        foxglove_port=args.foxglove,
        certs=(Path(args.certs) if args.certs else out / "certs").resolve() if args.secure else None,
        drain_limit_s=args.drain_limit, record_to=record_to,
        split_size_mb=args.split_size, split_duration_s=args.split_duration,
        policy_state=Path(args.policy_state).resolve() if args.policy_state else None)
    check_team(scenario, options.policy_state)        # an outside policy that cannot be made stops nothing
    if deployment is not None:
        from prl.mission.deployment import DeploymentError, describe_deployment, machine_options

        if args.machine is None:
            if args.dry_run:
                print(describe_deployment(scenario, options, deployment, args.json))
                return 0
            raise DeploymentError(f"--deploy {args.deploy}: name this machine's part with --machine NAME (machines: "
                                  f"{', '.join(deployment.machines)}), or see every part with --dry-run")
        options = machine_options(options, deployment, args.machine)
    if args.dry_run:
        from prl.mission.deployment import plan_data
        from prl.mission.plan import describe_plan

        print(json.dumps(plan_data(scenario, options), indent=2) if args.json else describe_plan(scenario, options))
        return 0
    mission = claim(out, args.run, scenario, args.resume, run, record_to)
    return Supervisor(scenario, dataclasses.replace(options, run=mission.run, resumed=mission.resumed)).run()


DEPLOYED_FLAGS = (("--listen", "listen"), ("--connect", "connect"), ("--link", "link"), ("--agents", "agents"),
                  ("--no-agents", "no_agents"), ("--no-world", "no_world"), ("--record/--no-record", "record"))
"""`prl up` flags whose values a deployment file gives: refused beside --deploy."""


def _up_everywhere(args: argparse.Namespace, deployment: Any, overrides: dict[str, Any]) -> int:
    """`--deploy FILE --scheduler ADDRESS`: every machine's part on its Dask worker, each given this command's
    scenario, overrides and the file (by its absolute path: it must be there on every machine)."""
    from common.config import toml_value
    from prl.mission.dispatch import run_everywhere
    from prl.runtime.lifecycle import stop_on_signals

    if args.machine is not None or args.dry_run:
        raise ScenarioError("--scheduler: runs every machine's part; leave out --machine and --dry-run")
    if not str(args.scheduler).startswith(("tcp://", "tls://")):
        raise ScenarioError(f"--scheduler {args.scheduler}: expected tcp://HOST:PORT (or tls://HOST:PORT)")
    out = Path(args.out or f"logs/runs/{deployment.run}").resolve()
    base = ([args.scenario] if args.scenario else []) + [
        arg for field, value in overrides.items() for arg in ("--set", f"{field}={toml_value(value)}")]
    base += ["--deploy", str(Path(args.deploy).resolve()), "--max-restarts", str(args.max_restarts)]

    def argv_of(machine: str) -> list[str]:
        return [*base, "--machine", machine, "--out", str(out / machine)]

    return run_everywhere(deployment, argv_of, out, args.scheduler, print, stop_on_signals())


def _deployment(args: argparse.Namespace, n_uavs: int) -> Any:
    """The deployment file of `--deploy` checked for a team of `n_uavs`, or None; the flags it replaces are refused."""
    from prl.mission.deployment import DeploymentError, load_deployment

    if args.deploy is None:
        if args.machine is not None or args.scheduler is not None:
            raise DeploymentError(f"{'--machine' if args.machine is not None else '--scheduler'}: only with "
                                  f"--deploy FILE")
        return None
    given = [flag for flag, name in DEPLOYED_FLAGS
             if (getattr(args, name) is not None if name == "record" else getattr(args, name))]
    if given:
        raise DeploymentError(f"--deploy {args.deploy}: {', '.join(given)} come from the file; give them there")
    deployment = load_deployment(Path(args.deploy), n_uavs)
    if args.run and args.run != deployment.run:
        raise DeploymentError(f"--run {args.run}: the deployment file {args.deploy} runs {deployment.run!r}")
    if args.machine is not None:
        deployment.part(args.machine)          # an unknown machine is refused before anything starts
    return deployment


def add_router(sub: Any) -> None:
    router = sub.add_parser("router", help="a zenoh router in this process (what `prl up` starts)")
    router.add_argument("--listen", action="append", help=f"endpoint to listen on (default {DEFAULT_ENDPOINT})")
    router.add_argument("--connect", action="append", default=[], help="another machine's router to link to")
    secure_arg(router)
    router.set_defaults(fn=cmd_router)


def cmd_router(args: argparse.Namespace) -> int:
    from common.zenoh_config import check_endpoint
    from prl.runtime import router

    certs = certs_of(args)
    listen = [check_endpoint(e, certs is not None) for e in (args.listen or [DEFAULT_ENDPOINT])]
    connect = [check_endpoint(e, certs is not None) for e in args.connect]
    return _node_main("router", lambda stop, log: router.main(listen, connect, stop, log, certs))


def add_world(sub: Any) -> None:
    world = sub.add_parser("world", help="the world node: physics, targets, every UAV's sensors")
    mission_args(world, node=True, policy_state=False)
    world.add_argument("--out", help="folder for world-result.json (average rewards) at the end")
    world.add_argument("--checkpoint", help="world checkpoint: resumed from when it exists, saved every "
                       "run.checkpoint_every cycles")
    world.set_defaults(fn=cmd_world)


def cmd_world(args: argparse.Namespace) -> int:
    from common.keys import check_run
    from common.zenoh_config import check_endpoint
    from world import node

    scenario = load(args, Runner.MISSION)
    run, connect = check_run(args.run), check_endpoint(args.connect)
    out = Path(args.out) if args.out else None
    ckpt = Path(args.checkpoint) if args.checkpoint else None
    certs = certs_of(args)
    return _node_main("world", lambda stop, log: node.main(scenario, run, connect, out, stop, log, ckpt, certs))


def add_agent(sub: Any) -> None:
    agent = sub.add_parser("agent", help="one UAV's agent node")
    mission_args(agent, node=True, policy_state=True)
    agent.add_argument("--uav", required=True, help="the UAVs this process hosts: an id (3), a range (1-100) or a "
                       "list of both (1,4,7-9), each 1..n_uavs")
    ckpt = agent.add_mutually_exclusive_group()
    ckpt.add_argument("--checkpoint", help="one UAV's checkpoint file: resumed from when it exists, saved "
                      "periodically and on exit")
    ckpt.add_argument("--checkpoint-dir", help="a folder of the hosted UAVs' checkpoints (uav-K.ckpt.json each)")
    agent.add_argument("--decision-delay", type=float, default=0.0, help="seconds to wait before each decision "
                       "(simulates a slow UAV)")
    agent.set_defaults(fn=cmd_agent)


def cmd_agent(args: argparse.Namespace) -> int:
    from agent import node
    from agent.checkpoint import checkpoint_name
    from agent.policies import policy_of_process
    from common.keys import check_run, identity_of, parse_uav_ids
    from common.zenoh_config import check_endpoint

    scenario = load(args, Runner.MISSION)
    uavs = parse_uav_ids(args.uav, scenario.world.n_uavs)
    run, connect = check_run(args.run), check_endpoint(args.connect)
    if args.checkpoint and len(uavs) > 1:
        raise ScenarioError(f"--checkpoint names one file, for one UAV: with --uav {args.uav} give --checkpoint-dir")
    if args.checkpoint:
        ckpts: dict[int, Path | None] = {uavs[0]: Path(args.checkpoint)}
    else:
        folder = Path(args.checkpoint_dir) if args.checkpoint_dir else None
        ckpts = {k: folder / checkpoint_name(k) if folder else None for k in uavs}
    certs = certs_of(args)
    policy = policy_of_process(scenario, uavs, Path(args.policy_state) if args.policy_state else None)
    if policy is not None and (args.checkpoint or args.checkpoint_dir):
        raise ScenarioError(f"--checkpoint: UAV {args.uav} does not fly the fuzzy learner (run.policies "
                            f"{scenario.run.policies}) and writes no checkpoint (its state comes from --policy-state); "
                            f"leave it out")
    return _node_main(identity_of(uavs), lambda stop, log: node.main(
        scenario, run, uavs, connect, ckpts, stop, log, args.decision_delay, certs, policy))


def add_record(sub: Any) -> None:
    rec = sub.add_parser("record", help="record every message of a run to MCAP (what `prl up` starts)")
    mission_args(rec, node=True, policy_state=False)
    rec.add_argument("--out", default="logs", help="folder for RUN-UTCTIME.mcap (default logs/)")
    rec.add_argument("--foxglove", type=int, nargs="?", const=8765, metavar="PORT",
                     help="also serve the channels live over the Foxglove WebSocket protocol (default port 8765)")
    rec.add_argument("--foxglove-host", default="127.0.0.1", help="address the live view binds (default 127.0.0.1)")
    split_args(rec)
    rec.add_argument("--drain-limit", type=positive, default=DRAIN_LIMIT_S, metavar="S",
                     help="when stopped, write what is still queued for at most S seconds (default 300), then "
                          "finish the file and exit 3 if messages were still coming")
    rec.add_argument("--priority", choices=("idle", "low", "normal"), default="low",
                     help="the CPU priority of the recording thread (zenoh's threads keep theirs): low (default, "
                          "nice 10), idle (Linux SCHED_IDLE: only CPU time nothing else wants) or normal; it queues "
                          "what it cannot write yet, never dropping it")
    rec.set_defaults(fn=cmd_record)


def cmd_record(args: argparse.Namespace) -> int:
    from common.keys import check_run
    from common.zenoh_config import check_endpoint
    from prl.recording import recorder

    scenario = load(args, Runner.MISSION)
    run, connect = check_run(args.run), check_endpoint(args.connect)
    out = Path(args.out)
    live_host = args.foxglove_host if args.foxglove is not None else None
    certs = certs_of(args)
    split = split_of(args)
    return _node_main("recorder", lambda stop, log: recorder.main(scenario, run, connect, out, stop, log,
                                                                  live_host, args.foxglove or 0, certs,
                                                                  args.priority, args.drain_limit, split))


def add_certs(sub: Any) -> None:
    certs = sub.add_parser("certs", help="certificates for the secure profile")
    certs_sub = certs.add_subparsers(dest="certs_command", required=True)
    mach = certs_sub.add_parser("machine", help="one machine's files (its nodes' keys and certificates, ca.pem, the "
                                               "router's users if it runs one; never the CA key) into a new folder")
    mach.add_argument("nodes", nargs="+", metavar="NODE", help="the machine's nodes: world, recorder, supervisor, "
                                                                 "router, agent-K, host-1-150 ...")
    mach.add_argument("--from", dest="source", required=True, help="the certificates folder make_certs.sh wrote")
    mach.add_argument("--to", required=True, help="a new folder to copy to that machine")
    mach.set_defaults(fn=cmd_certs_machine)


def cmd_certs_machine(args: argparse.Namespace) -> int:
    from prl.mission.certs import write_machine

    written = write_machine(Path(args.source), args.nodes, Path(args.to))
    print(f"wrote {len(written)} files into {args.to}: {', '.join(p.name for p in written)}")
    return 0
