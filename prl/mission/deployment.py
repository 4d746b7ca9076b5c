"""A mission across machines from one file: `prl up SCENARIO --deploy FILE --machine NAME` starts that machine's
part, `prl up SCENARIO --deploy FILE --dry-run` prints every machine's. The file (TOML) names the run, the machines
(the endpoint each one's router listens on, the machines whose routers it dials, labels), where the world and the
recorder run, and which UAVs each machine carries, explicitly or as a spread of the rest of the team:

    run = "mission1"
    spread = ["b", "c"]            # the UAVs no machine names, in equal consecutive runs over these, in order

    [machines.a]
    listen = "tcp/10.0.0.1:7447"
    runs = ["world", "recorder"]
    uavs = "1-100"                 # as `--agents` takes them: 3, 1-100, 1,4,7-9
    agents_per_process = 50        # default: prl up's choice
    links = []                     # machines whose routers its router dials (default: the world's machine)
    labels = ["head"]

It is checked whole before anything starts: an error names the file and the field (DeploymentError, exit 2).
Its fingerprint is part of the mission's identity (`run.deployment` of every process's scenario), so a machine
started with another file is refused by the world, naming that field.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec

from common.config import Scenario
from common.errors import PrlError
from common.keys import KeyExpressionError, check_run, parse_uav_ids, uav_spec
from common.validation import explain
from common.zenoh_config import EndpointError, check_endpoint
from prl.mission.options import UpOptions
from prl.mission.plan import default_per_process, describe_plan, endpoint_of, plan

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


class DeploymentError(PrlError):
    """A deployment file that is broken, or does not fit the scenario or the machine asked for."""


class _MachineFields(msgspec.Struct, forbid_unknown_fields=True):
    listen: str
    runs: list[Literal["world", "recorder"]] = []
    uavs: str = ""
    agents_per_process: Annotated[int, msgspec.Meta(ge=1)] | None = None
    links: list[str] | None = None
    labels: list[str] = []


class _FileFields(msgspec.Struct, forbid_unknown_fields=True):
    run: str
    machines: dict[str, dict[str, Any]]          # each checked on its own, so an error names its machine
    spread: list[str] = []


@dataclass(frozen=True)
class Machine:
    """One machine's part of the mission."""

    name: str
    listen: str                             # the endpoint its router listens on (the others dial it)
    runs: tuple[str, ...]                   # of "world", "recorder"
    uavs: tuple[int, ...]                   # the UAVs it carries
    agents_per_process: int | None          # None: prl up's choice
    links: tuple[str, ...]                  # the machines whose routers its router dials
    labels: tuple[str, ...]


@dataclass(frozen=True)
class Deployment:
    """The machines of a mission, checked against a team of `n_uavs`."""

    source: str
    run: str
    machines: dict[str, Machine]

    def part(self, name: str) -> Machine:
        """Machine `name`'s part, or DeploymentError naming the machines there are."""
        if name not in self.machines:
            raise DeploymentError(f"{self.source}: no machine {name!r} (machines: {', '.join(self.machines)})")
        return self.machines[name]

    def link_endpoints(self, name: str) -> list[str]:
        """The endpoints machine `name`'s router dials."""
        return [self.machines[other].listen for other in self.part(name).links]

    def describe(self) -> dict[str, Any]:
        """The deployment as plain data, every machine's part resolved (what summary.json and --json show)."""
        return {"source": self.source, "fingerprint": self.fingerprint, **self._resolved()}

    def _resolved(self) -> dict[str, Any]:
        return {"run": self.run, "machines": {
            m.name: {"listen": m.listen, "runs": list(m.runs), "uavs": uav_spec(list(m.uavs)) if m.uavs else "",
                     "agents_per_process": m.agents_per_process, "links": list(m.links), "labels": list(m.labels)}
            for m in self.machines.values()}}

    @property
    def fingerprint(self) -> str:
        """The identity of the resolved deployment (every machine's part, not the file's text): 16 hex digits."""
        return hashlib.sha256(json.dumps(self._resolved(), sort_keys=True).encode()).hexdigest()[:16]


def load_deployment(path: Path, n_uavs: int) -> Deployment:
    """The deployment file at `path` for a team of `n_uavs`, checked whole (DeploymentError naming the file and the
    field of the first problem)."""
    source = str(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise DeploymentError(f"{source}: cannot read the deployment file: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise DeploymentError(f"{source}: not TOML: {exc}") from None
    fields = _checked(_FileFields, data, source, "")
    machines = {name: _checked(_MachineFields, values, source, f"machines.{name}")
                for name, values in fields.machines.items()}
    return _resolve(source, fields, machines, n_uavs)


def _checked(cls: type[msgspec.Struct], data: Any, source: str, where: str) -> Any:
    """`data` as `cls` (msgspec, strict), or DeploymentError naming the file and the field (`where` its table)."""
    try:
        return msgspec.convert(data, cls, strict=True)
    except msgspec.ValidationError as exc:
        refusal = explain(str(exc), data)
        table = f"{where}." if where else ""
        if not refusal.path:
            if refusal.field is not None and "unknown" in refusal.reason:
                known = ", ".join(cls.__struct_fields__)
                raise DeploymentError(f"{source}: {table}{refusal.field}: unknown field (known: {known})") from None
            raise DeploymentError(f"{source}: {where or 'the file'}: {refusal.reason}") from None
        raise DeploymentError(f"{source}: {table}{refusal.where('')[1:]}: {refusal.got()}") from None


def _resolve(source: str, fields: _FileFields, machines_fields: dict[str, _MachineFields], n_uavs: int
             ) -> Deployment:
    def fail(where: str, what: str) -> DeploymentError:
        return DeploymentError(f"{source}: {where}: {what}")

    try:
        run = check_run(fields.run)
    except KeyExpressionError as exc:
        raise fail("run", str(exc)) from None
    if not fields.machines:
        raise fail("machines", "no machine")
    names = list(fields.machines)
    for name in names:
        if not _NAME.match(name):
            raise fail(f"machines.{name}", "a machine's name is 1-64 letters, digits, '_', '-' or '.'")
    worlds = [name for name, m in machines_fields.items() if "world" in m.runs]
    recorders = [name for name, m in machines_fields.items() if "recorder" in m.runs]
    if len(worlds) != 1:
        raise fail("runs", f"exactly one machine runs the world, here {len(worlds)} ({', '.join(worlds) or 'none'})")
    if len(recorders) > 1:
        raise fail("runs", f"at most one machine runs the recorder, here {len(recorders)} ({', '.join(recorders)})")
    world = worlds[0]
    carried: dict[int, str] = {}
    uavs: dict[str, list[int]] = {}
    for name, m in machines_fields.items():
        where = f"machines.{name}"
        try:
            check_endpoint(m.listen)
        except EndpointError as exc:
            raise fail(f"{where}.listen", str(exc)) from None
        if len(set(m.runs)) != len(m.runs):
            raise fail(f"{where}.runs", f"a role named twice: {m.runs}")
        for other in m.links or []:
            if other not in fields.machines or other == name:
                raise fail(f"{where}.links", f"{other!r} is not another machine (machines: {', '.join(names)})")
        try:
            uavs[name] = parse_uav_ids(m.uavs, n_uavs, "uavs") if m.uavs else []
        except KeyExpressionError as exc:
            raise fail(f"{where}.uavs", str(exc)) from None
        for k in uavs[name]:
            if k in carried:
                raise fail(f"{where}.uavs", f"UAV {k} is carried by machine {carried[k]} too")
            carried[k] = name
    for name in fields.spread:
        if name not in fields.machines:
            raise fail("spread", f"{name!r} is not a machine (machines: {', '.join(names)})")
        if uavs[name]:
            raise fail("spread", f"machine {name} names its uavs and is in the spread: choose one")
    if len(set(fields.spread)) != len(fields.spread):
        raise fail("spread", f"a machine named twice: {fields.spread}")
    rest = [k for k in range(1, n_uavs + 1) if k not in carried]
    if rest and not fields.spread:
        raise fail("machines", f"UAVs {uav_spec(rest)} are carried by no machine (name them in a machine's uavs, "
                               f"or list machines in spread)")
    for i, name in enumerate(fields.spread):      # equal consecutive runs, the first ones one longer
        share, extra = divmod(len(rest), len(fields.spread))
        start = i * share + min(i, extra)
        uavs[name] = rest[start:start + share + (i < extra)]
    machines = {name: Machine(name, m.listen, tuple(m.runs), tuple(uavs[name]), m.agents_per_process,
                              tuple(m.links if m.links is not None else ([world] if name != world else [])),
                              tuple(m.labels))
                for name, m in machines_fields.items()}
    return Deployment(source, run, machines)


def machine_options(base: UpOptions, deployment: Deployment, name: str) -> UpOptions:
    """`prl up`'s options for machine `name`'s part: its router's endpoint and links, its UAVs, its roles; the run,
    scenario and the rest as `base` has them (every machine is given the same)."""
    part = deployment.part(name)
    secure = base.certs is not None
    return dataclasses.replace(
        base, run=deployment.run, listen=check_endpoint(part.listen, secure),
        link=[check_endpoint(ep, secure) for ep in deployment.link_endpoints(name)], connect=None,
        agents=list(part.uavs), agents_per_process=part.agents_per_process or default_per_process(len(part.uavs)),
        start_world="world" in part.runs, record="recorder" in part.runs,
        deployment={**deployment.describe(), "machine": name})


def plan_data(scenario: Scenario, opt: UpOptions) -> dict[str, Any]:
    """One machine's plan as data: its router (listen, links) and each process (argv, readiness, restarts)."""
    endpoint = endpoint_of(opt, "<a free port>")
    processes = []
    for proc_name, proc in plan(scenario, opt, endpoint).items():
        ready = "its session opens" if proc_name == "router" else "its liveliness token"
        processes.append({"name": proc_name, "argv": proc.argv, "ready_when": ready,
                          "restarts": opt.max_restarts if proc_name != "router" else 0})
    return {"run": opt.run, "router": {"listen": endpoint, "links": opt.link, "starts": opt.connect is None},
            "out": str(opt.out), "record": opt.record, "processes": processes}


def describe_deployment(scenario: Scenario, base: UpOptions, deployment: Deployment, as_json: bool) -> str:
    """`prl up --deploy FILE --dry-run`: every machine's processes and links (text, or JSON); nothing starts."""
    parts = {name: machine_options(base, deployment, name) for name in deployment.machines}
    if as_json:
        return json.dumps({"deployment": deployment.describe(), "scenario": scenario.name,
                           "fingerprint": scenario.fingerprint,
                           "machines": {name: plan_data(scenario, opt) for name, opt in parts.items()}}, indent=2)
    lines = [f"prl up --deploy {deployment.source} --dry-run: nothing is started; {len(parts)} machines, run "
             f"{deployment.run}, deployment {deployment.fingerprint}"]
    for name, opt in parts.items():
        m = deployment.part(name)
        lines += ["", f"machine {name}: `prl up ... --deploy {deployment.source} --machine {name}`; roles "
                      f"{', '.join(m.runs) or 'none'}; UAVs {uav_spec(list(m.uavs)) if m.uavs else 'none'}"
                      f"{'; labels ' + ', '.join(m.labels) if m.labels else ''}",
                  describe_plan(scenario, opt)]
    return "\n".join(lines)
