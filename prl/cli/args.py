"""Arguments many commands share: the scenario and its overrides, the mission shortcuts, a node's run and router,
the secure profile, a recording's split, and argument types that refuse bad values by name."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from common.config import Scenario, load_scenario, parse_override, resolve_field
from common.errors import ScenarioError
from common.scope import Runner
from common.zenoh_config import DEFAULT_ENDPOINT

if TYPE_CHECKING:
    from prl.recording.writer import Split

DEFAULT_RUN = "default"


def scenario_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", nargs="?", default=None, metavar="SCENARIO",
                        help="scenario file or built-in name (default: paper)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE",
                        help="override a scenario field, e.g. --set world.flee_distance=0.4 (repeatable)")


SHORTCUTS = {"seed": ("--seed", "run.seed", int, "alias of --set run.seed=N"),
             "lam": ("--lambda", "learning.td_lambda", float, "alias of --set learning.td_lambda=L"),
             "steps": ("--steps", "run.train_steps", int, "alias of --set run.train_steps=N"),
             "clock": ("--clock", "run.clock", str, "alias of --set run.clock=CLOCK")}
"""The shortcut options: their flag, the scenario field they are aliases of, their type and help."""


def shortcut_args(parser: argparse.ArgumentParser, *names: str, **helps: str) -> None:
    """The shortcut options `names` (all of them by default), with a command's own help where `helps` gives one."""
    for name in names or SHORTCUTS:
        flag, _, kind, doc = SHORTCUTS[name]
        extra: dict[str, Any] = {"choices": ("lockstep", "async")} if name == "clock" else {}
        parser.add_argument(flag, dest=name, type=kind, help=helps.get(name, doc), **extra)


def policy_args(parser: argparse.ArgumentParser, with_state: bool = True) -> None:
    parser.add_argument("--policy", action="append", metavar="SPEC", help="alias of --set run.policies: the policy "
                        "of the whole team (fuzzy, random, greedy or module:Class) or of some UAVs (IDS=NAME, e.g. "
                        "--policy 1-2=fuzzy --policy 3=greedy); UAVs not named fly fuzzy; every process of a mission "
                        "is given the same (repeatable)")
    if with_state:
        parser.add_argument("--policy-state", metavar="FILE", help="the saved state (JSON) the team's module:Class "
                            "policy loads")


def mission_args(parser: argparse.ArgumentParser, node: bool, policy_state: bool) -> None:
    """What every command of a mission takes alike: the scenario, its shortcuts and the team's policies; a node's
    run and router (`node`); the outside policy's state (`policy_state`)."""
    scenario_args(parser)
    shortcut_args(parser)
    policy_args(parser, policy_state)
    if node:
        node_args(parser)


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
    for attr, (flag, field, _, _) in SHORTCUTS.items():
        value = getattr(args, attr, None)
        if value is not None:
            put(field, value, f"{flag} {value}")
    if getattr(args, "policy", None):
        spec = ";".join(args.policy)
        put("run.policies", spec, " ".join(f"--policy {p}" for p in args.policy))
    return {field: value for field, (value, _) in given.items()}


def load(args: argparse.Namespace, runner: Runner) -> Scenario:
    """The scenario with every override applied; refuses a field `runner` cannot honour."""
    overrides = overrides_of(args)
    runner.refuse_ignored(overrides)
    return load_scenario(args.scenario, overrides)


def node_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run", default=DEFAULT_RUN, help=f"run id shared by every node (default {DEFAULT_RUN})")
    parser.add_argument("--connect", default=DEFAULT_ENDPOINT, help=f"router endpoint (default {DEFAULT_ENDPOINT})")
    secure_arg(parser)


def secure_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--secure", metavar="CERTS", help="secure profile: mutual TLS, login and access control "
                        "with the certificates in CERTS (deploy/zenoh/make_certs.sh); endpoints must be tls/")


def certs_of(args: argparse.Namespace) -> Path | None:
    return Path(args.secure).resolve() if args.secure else None


def split_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--split-size", type=positive, metavar="MB", help="start the recording's next file once "
                        "this one holds MB megabytes (each file complete and indexed on its own)")
    parser.add_argument("--split-duration", type=positive, metavar="S", help="start the recording's next file "
                        "once this one spans S seconds of mission (log) time")


def split_of(args: argparse.Namespace) -> Split:
    from prl.recording.writer import Split

    return Split(round(args.split_size * 1e6) if args.split_size else None,
                 round(args.split_duration * 1e9) if args.split_duration else None)


def at_least_one(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value}: must be at least 1")
    return value


def positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive number")
    return value
