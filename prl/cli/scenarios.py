"""Commands that describe what a run is made of: `prl scenarios`, `prl scenario show|fields` and `prl messages`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from common.config import builtin_names, builtin_text, field_docs, load_scenario
from common.errors import ScenarioError


def add_commands(sub: Any) -> None:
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


def cmd_scenario_fields(args: argparse.Namespace) -> int:
    for key, doc, default in field_docs():
        print(f"{key:32s} {str(list(default) if isinstance(default, tuple) else default):>24s}  {doc}")
    return 0


def cmd_messages(args: argparse.Namespace) -> int:
    from rich.console import Console

    from prl.cli.contract import print_contract

    print_contract(Console(width=max(Console().width, 120)))
    return 0
