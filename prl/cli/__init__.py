"""The `prl` command line: parsing and printing only, one module per command group, each command's parser beside
its body. Every command that runs a scenario takes an optional SCENARIO (a file path or a built-in name; default:
the paper's) and `--set section.field=value` overrides.

Exit statuses (`prl --help` prints them): common.errors.ExitCode.
"""

from __future__ import annotations

import argparse
import sys

from common.errors import ExitCode, PrlError
from prl.cli import bench, experiments, mission, recordings, scenarios
from prl.runtime.lifecycle import die_with_parent

GROUPS = (scenarios, experiments, mission, recordings, bench)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="prl", description=__doc__.splitlines()[0],
                                     epilog="exit status:\n" + ExitCode.table(),
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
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
        return ExitCode.INTERRUPTED
