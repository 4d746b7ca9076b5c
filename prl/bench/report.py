"""Benchmark results: a readable table on the terminal and a JSON file in logs/bench/ with a flat
`figures` map (units in the names) plus the machine and package versions it was measured on."""

from __future__ import annotations

import json
import os
import platform
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from common import provenance
from common.provenance import git_revision, pkg_version, utc_stamp

BENCH_DIR = Path("logs/bench")


def machine() -> dict[str, Any]:
    return {"cores": os.cpu_count(), "python": platform.python_version(), **provenance.machine(),
            "versions": {p: pkg_version(p) for p in ("prl", "numpy", "eclipse-zenoh", "mcap", "msgpack")},
            "git_revision": git_revision()}


def report(name: str, title: str, figures: dict[str, float], params: dict[str, Any] | None = None,
           out: Path = BENCH_DIR) -> Path:
    """Print the figures as a table and write logs/bench/{name}-{UTC time}.json; returns its path."""
    table = Table(title=title)
    table.add_column("figure")
    table.add_column("value", justify="right")
    for key, value in figures.items():
        table.add_row(key, f"{value:,.3g}" if abs(value) < 100 else f"{value:,.0f}")
    Console().print(table)
    out.mkdir(parents=True, exist_ok=True)
    stamp = utc_stamp()
    path = out / f"{name}-{stamp}.json"
    path.write_text(json.dumps({"benchmark": name, "measured_at": stamp, "machine": machine(),
                                "params": params or {}, "figures": figures}, indent=2) + "\n")
    print(f"wrote {path}")
    return path
