"""Which processes a `prl up` mission runs, with which arguments: the router (unless it uses one already running),
the recorder, the world and the agents, every one given the same scenario arguments."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

from prl.procs import Proc

if TYPE_CHECKING:
    from prl.supervisor import UpOptions


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "prl.cli", *args]


def scenario_argv(opt: UpOptions) -> list[str]:
    """The scenario and its overrides, as every process of the mission is given them."""
    argv = [opt.scenario_spec] if opt.scenario_spec else []
    for o in opt.cli_overrides:
        argv += ["--set", o]
    return argv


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
    for k in opt.agents:
        procs[f"agent-{k}"] = Proc(f"agent-{k}", _cli("agent", *common, "--uav", str(k), "--checkpoint",
                                                      str(out / "checkpoints" / f"uav-{k}.ckpt.json")), logs)
    return procs
