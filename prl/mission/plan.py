"""Which processes a `prl up` mission runs, with which arguments: the router (unless it uses one already running),
the recorder, the world and the agents, every one given the same scenario arguments. Pure data: nothing starts here."""

from __future__ import annotations

import math
import os
import shlex

from common.config import Scenario, toml_value
from common.keys import identity_of, uav_spec
from common.policy_spec import team_policies
from prl.mission.options import UpOptions
from prl.runtime.launch import prl_command
from prl.runtime.processes import Proc


def scenario_argv(opt: UpOptions) -> list[str]:
    """The scenario and its overrides, as every process of the mission is given them."""
    argv = [opt.scenario_spec] if opt.scenario_spec else []
    for field, value in opt.overrides.items():
        argv += ["--set", f"{field}={toml_value(value)}"]
    return argv


ONE_PER_PROCESS_UP_TO = 10
"""Teams of at most this many agents (on one machine) run one process per UAV by default, the paper's shape."""


def default_per_process(agents: int, cores: int | None = None) -> int:
    """UAVs per agent process when `--agents-per-process` is not given: one for small teams, else as many as make
    one host per core."""
    if agents <= ONE_PER_PROCESS_UP_TO:
        return 1
    return math.ceil(agents / max(cores or os.cpu_count() or 1, 1))


def agent_groups(agents: list[int], per_process: int, policies: dict[int, str] | None = None) -> dict[str, list[int]]:
    """The agent processes by name and the UAVs each hosts: `agent-K` for one UAV, `host-A-B` (its first and last
    UAV) for more, in runs of `per_process` consecutive ids of `agents`, a run ending where the policy changes (a
    process hosts UAVs of one policy; `policies`: each UAV's)."""
    runs: list[list[int]] = []
    for k in agents:
        if not runs or len(runs[-1]) == per_process or (policies and policies[k] != policies[runs[-1][0]]):
            runs.append([])
        runs[-1].append(k)
    return {identity_of(g): g for g in runs}


def _split_argv(opt: UpOptions) -> list[str]:
    return [arg for flag, value in (("--split-size", opt.split_size_mb), ("--split-duration", opt.split_duration_s))
            if value is not None for arg in (flag, str(value))]


def plan(scenario: Scenario, opt: UpOptions, endpoint: str) -> dict[str, Proc]:
    """The mission's processes by name, in start order (the supervisor starts the router and recorder first)."""
    logs, out = opt.out / "logs", opt.out
    secure = ["--secure", str(opt.certs)] if opt.certs is not None else []
    common = [*scenario_argv(opt), "--run", opt.run, "--connect", endpoint, *secure]
    procs: dict[str, Proc] = {}
    if not opt.connect:
        links = [arg for ep in opt.link for arg in ("--connect", ep)]
        procs["router"] = Proc("router", prl_command("router", "--listen", endpoint, *links, *secure), logs)
    if opt.record:
        live = ["--foxglove", str(opt.foxglove_port)] if opt.foxglove_port is not None else []
        procs["recorder"] = Proc("recorder", prl_command("record", *common, "--out", str(opt.recordings),
                                                         "--drain-limit", str(opt.drain_limit_s), *_split_argv(opt),
                                                         *live), logs)
    if opt.start_world:
        procs["world"] = Proc("world", prl_command("world", *common, "--out", str(out), "--checkpoint",
                                                   str(out / "checkpoints" / "world.ckpt.json")), logs)
    policies = team_policies(scenario.run.policies, scenario.world.n_uavs)
    for name, uavs in agent_groups(opt.agents, opt.agents_per_process, policies).items():
        flies = policies[uavs[0]]
        if flies == "fuzzy":               # only the fuzzy learner checkpoints
            own = ["--checkpoint-dir", str(out / "checkpoints")]
        else:                              # an outside policy loads the team's saved state
            own = ["--policy-state", str(opt.policy_state)] if opt.policy_state and ":" in flies else []
        procs[name] = Proc(name, prl_command("agent", *common, "--uav", uav_spec(uavs), *own), logs)
    return procs


def endpoint_of(opt: UpOptions, port: int | str) -> str:
    """The router endpoint every process connects to: the one given, else 127.0.0.1:`port` (tls/ when secure)."""
    return opt.connect or opt.listen or f"{'tls' if opt.certs is not None else 'tcp'}/127.0.0.1:{port}"


def describe_plan(scenario: Scenario, opt: UpOptions) -> str:
    """`prl up --dry-run`: the processes and their command lines, the endpoints, the output and record folders."""
    endpoint = endpoint_of(opt, "<a free port>")
    router = (f"uses the running router {opt.connect}" if opt.connect else
              f"starts a router on {endpoint}" + (f", linked to {', '.join(opt.link)}" if opt.link else ""))
    procs = plan(scenario, opt, endpoint)
    lines = ["prl up --dry-run: nothing is started",
             f"run {opt.run}, scenario {scenario.name} (fingerprint {scenario.fingerprint}), "
             f"{scenario.world.n_uavs} UAVs, clock {scenario.run.clock}, policies {scenario.run.policies}",
             f"router: {router}",
             f"output: {opt.out} (logs in {opt.out / 'logs'}, checkpoints in {opt.out / 'checkpoints'})",
             f"recordings: {opt.recordings if opt.record else 'none (--no-record)'}",
             f"secure: {opt.certs if opt.certs is not None else 'no'}",
             f"processes ({len(procs)}):"]
    for name, proc in procs.items():
        lines.append(f"  {name}: {shlex.join(proc.argv)}")
    return "\n".join(lines)
