"""Which processes a `prl up` mission runs, with which arguments: the router (unless it uses one already running),
the recorder, the world and the agents, every one given the same scenario arguments."""

from __future__ import annotations

import math
import os
import sys
from typing import TYPE_CHECKING

from common.keys import identity_of, uav_spec
from prl.runtime.processes import Proc

if TYPE_CHECKING:
    from prl.mission.supervisor import UpOptions


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "prl.cli", *args]


def scenario_argv(opt: UpOptions) -> list[str]:
    """The scenario and its overrides, as every process of the mission is given them."""
    argv = [opt.scenario_spec] if opt.scenario_spec else []
    for o in opt.cli_overrides:
        argv += ["--set", o]
    return argv


ONE_PER_PROCESS_UP_TO = 10
"""Teams of at most this many agents (on one machine) run one process per UAV by default, the paper's shape."""


def default_per_process(agents: int, cores: int | None = None) -> int:
    """UAVs per agent process when `--agents-per-process` is not given: one for small teams, else as many as make
    one host per core."""
    if agents <= ONE_PER_PROCESS_UP_TO:
        return 1
    return math.ceil(agents / max(cores or os.cpu_count() or 1, 1))


def agent_groups(agents: list[int], per_process: int) -> dict[str, list[int]]:
    """The agent processes by name and the UAVs each hosts: `agent-K` for one UAV, `host-A-B` (its first and last
    UAV) for more, in runs of `per_process` consecutive ids of `agents`."""
    groups = [agents[i:i + per_process] for i in range(0, len(agents), per_process)]
    return {process_of(g): g for g in groups}


def process_of(uavs: list[int]) -> str:
    """An agent process's name: its secure identity (`agent-K`, `host-A-B`)."""
    return identity_of(uavs)


def plan(opt: UpOptions, endpoint: str) -> dict[str, Proc]:
    """The mission's processes by name, in start order (the supervisor starts the router and recorder first)."""
    logs, out = opt.out / "logs", opt.out
    secure = ["--secure", str(opt.certs)] if opt.certs is not None else []
    common = [*scenario_argv(opt), "--run", opt.run, "--connect", endpoint, *secure]
    procs: dict[str, Proc] = {}
    if not opt.connect:
        links = [arg for ep in opt.link for arg in ("--connect", ep)]
        procs["router"] = Proc("router", _cli("router", "--listen", endpoint, *links, *secure), logs)
    if opt.record:
        live = ["--foxglove", str(opt.foxglove_port)] if opt.foxglove_port is not None else []
        procs["recorder"] = Proc("recorder", _cli("record", *common, "--out", str(opt.recordings), "--drain-limit",
                                                  str(opt.drain_limit_s), *opt.split_args, *live), logs)
    if opt.start_world:
        procs["world"] = Proc("world", _cli("world", *common, "--out", str(out), "--checkpoint",
                                            str(out / "checkpoints" / "world.ckpt.json")), logs)
    for name, uavs in agent_groups(opt.agents, opt.agents_per_process).items():
        procs[name] = Proc(name, _cli("agent", *common, "--uav", uav_spec(uavs), "--checkpoint-dir",
                                      str(out / "checkpoints")), logs)
    return procs
