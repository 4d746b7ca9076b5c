"""The packages type-check: mypy (configured in pyproject.toml) finds no error in common, world, agent and prl. It
checks what the clocks and brains use of their node or host against the Protocols they declare
(`world.clocks.ClockedWorld`, `agent.clocks.ClockedHost`, `agent.brain.BrainHost` and `Brain`)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_mypy_finds_no_error():
    out = subprocess.run([sys.executable, "-m", "mypy", "--no-incremental"], capture_output=True, text=True,
                         timeout=600, cwd=ROOT)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
    assert out.stdout.startswith("Success: no issues found"), out.stdout
