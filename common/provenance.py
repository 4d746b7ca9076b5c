"""Where a computation ran, as far as its last bits depend on it: the CPU model and the SIMD kernels numpy
dispatches to on it.

numpy picks its reduction kernels (sums, dot products) by CPU feature at import, so the same code on the same
inputs can differ in the last bits between two machines (seen: an Intel and an AMD EPYC VM). Results are exact
between two computations on one machine; across machines they agree within a tolerance. Recording both in the
provenance lets a reader comparing two machines see why.
"""

from __future__ import annotations

import platform
import socket
import subprocess
from datetime import datetime, timezone
from importlib import import_module, metadata
from pathlib import Path
from typing import Any

import numpy as np


def cpu_model() -> str:
    """The CPU's model name (Linux /proc/cpuinfo), else what `platform` says, else "unknown"."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def numpy_simd() -> dict[str, list[str]]:
    """numpy's SIMD baseline (compiled in) and the dispatched features this CPU has (chosen at run time)."""
    try:                      # a private module numpy ships no stub for
        umath = import_module("numpy._core._multiarray_umath")
    except ImportError:       # numpy < 2
        umath = import_module("numpy.core._multiarray_umath")
    features = getattr(umath, "__cpu_features__", {})
    return {"baseline": list(getattr(umath, "__cpu_baseline__", [])),
            "dispatched": [f for f in getattr(umath, "__cpu_dispatch__", []) if features.get(f)]}


def machine() -> dict[str, Any]:
    """This machine, for a result's provenance: host, CPU model, numpy version and its SIMD features."""
    simd = numpy_simd()
    return {"host": socket.gethostname(), "cpu": cpu_model(), "machine": platform.machine(),
            "numpy": np.__version__, "numpy_simd_baseline": simd["baseline"],
            "numpy_simd_dispatched": simd["dispatched"]}


def pkg_version(name: str) -> str:
    """An installed package's version, or "unknown"."""
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "unknown"


def git_revision() -> str:
    """The git commit of the checkout the code runs from, or "unknown" (an installed copy has none)."""
    try:
        here = Path(__file__).resolve().parent
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5)
        return out.stdout.strip() if out.returncode == 0 else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def utc_stamp() -> str:
    """Now in UTC as run ids and file names carry it: 20261218T072525Z."""
    return datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
