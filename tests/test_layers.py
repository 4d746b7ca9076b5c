"""The layers, enforced: the model is pure (no zenoh, msgpack or mcap when it is imported), and zenoh is imported
only at the edge (common/bus.py) and by the benchmarks that measure it raw."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MODEL = ("agent.fuzzy", "agent.learner", "agent.policy", "world.dynamics", "world.sensors", "common.geometry",
         "common.config")
ZENOH_ALLOWED = {"common/bus.py", "prl/bench/distributed.py", "prl/bench/echo.py"}


def test_importing_the_model_loads_no_network_or_recording_library():
    code = ("import sys\nimport " + ", ".join(MODEL) +
            "\nprint(sorted(m for m in ('zenoh', 'msgpack', 'mcap', 'orjson') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", out.stdout


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def test_zenoh_is_imported_only_at_the_edge():
    importers = {str(p.relative_to(ROOT)) for package in ("common", "world", "agent", "prl")
                 for p in (ROOT / package).rglob("*.py") if "zenoh" in _imports(p)}
    assert importers == ZENOH_ALLOWED, importers


def test_the_world_and_the_agent_never_import_each_other_and_common_imports_neither():
    crossing = {str(p.relative_to(ROOT)): sorted(_imports(p) & forbidden)
                for package, forbidden in (("world", {"agent", "prl"}), ("agent", {"world", "prl"}),
                                           ("common", {"world", "agent", "prl"}))
                for p in (ROOT / package).rglob("*.py") if _imports(p) & forbidden}
    assert crossing == {}, crossing
