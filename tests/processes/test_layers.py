"""The model is pure: importing it, in a fresh interpreter, loads no zenoh, msgpack, mcap or orjson."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MODEL = ("agent.fuzzy", "agent.learner", "agent.fuzzy_pair", "world.dynamics", "world.sensors", "common.geometry",
         "common.config")


def test_importing_the_model_loads_no_network_or_recording_library():
    code = ("import sys\nimport " + ", ".join(MODEL) +
            "\nprint(sorted(m for m in ('zenoh', 'msgpack', 'mcap', 'orjson') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", out.stdout

