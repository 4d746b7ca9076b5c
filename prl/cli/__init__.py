"""The `prl` command line: parsing and printing only, one module per command group, each command's parser beside
its body. Every command that runs a scenario takes an optional SCENARIO (a file path or a built-in name; default:
the paper's) and `--set section.field=value` overrides.

Exit status: 0 on success, 2 on bad input (a scenario, calibration, checkpoint, folder or argument that is
broken or belongs to another mission), 1 on a failure while running (e.g. an unreachable router); `prl up` exits 3
when the mission ran to its end incomplete; `prl record` also exits 3 (stopped at its drain limit) or 4 (a write
error stopped the recording).
"""

from __future__ import annotations

import argparse
import sys

from common.errors import PrlError
from prl.cli import bench, experiments, mission, recordings, scenarios
from prl.runtime.lifecycle import die_with_parent

GROUPS = (scenarios, experiments, mission, recordings, bench)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="prl", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for group in GROUPS:
        group.add_commands(sub)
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
