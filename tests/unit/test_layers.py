"""The layers, enforced: no import circle, each package imports only what it may, and zenoh is imported only at the
edge (common/zenoh_config.py, common/zenoh_session.py) and by the benchmarks that measure it raw."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
ZENOH_ALLOWED = {"common/zenoh_config.py", "common/zenoh_session.py",   # and the benches that measure zenoh itself:
                 "prl/bench/distributed.py", "prl/bench/echo.py", "prl/bench/siblings.py", "prl/bench/bundle.py"}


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


PACKAGES = ("cli", "mission", "recording", "experiments", "runtime", "bench")
MAY_USE = {          # the prl packages each may import (besides itself, common, world and agent)
    "env": set(),
    "cli": {"env", "mission", "recording", "experiments", "runtime", "bench"},
    "mission": {"runtime", "recording"},
    "recording": {"runtime", "experiments"},     # `prl plot` draws with experiments.plots
    "experiments": {"env", "runtime"},
    "runtime": set(),
    "bench": {"env", "mission", "recording", "experiments", "runtime"},
}
MAY_USE_IN_EXPERIMENTS = {"recording": {"experiments.plots"}}   # and of experiments, only that module
LAUNCHER = "prl/runtime/launch.py"     # names prl.cli to run it as a process (`python -m prl.cli`), not to import it


def _prl_modules() -> set[str]:
    """Every module and package of prl, dotted."""
    found = set()
    for p in (ROOT / "prl").rglob("*.py"):
        parts = p.relative_to(ROOT).with_suffix("").parts
        found.add(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return found


def _dependencies(path: Path, modules: set[str]) -> set[str]:
    """The prl modules `path` imports (`from prl.x import y` counts as prl.x.y when that is a module) or names in a
    string (a resource package, a module run with -m)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            subs = {f"{node.module}.{a.name}" for a in node.names} & modules
            found |= subs or {node.module}
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and "." in node.value \
                and node.value in modules:
            found.add(node.value)
    return {m for m in found if m == "prl" or m.startswith("prl.")}


def _package_of(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def test_feature_packages_import_only_the_packages_they_may_and_only_their_public_modules():
    modules = _prl_modules()
    public = {pkg: set(getattr(importlib.import_module(f"prl.{pkg}"), "PUBLIC", ())) for pkg in PACKAGES}
    wrong = {}
    for path in (ROOT / "prl").rglob("*.py"):
        parts = path.relative_to(ROOT).parts
        own = parts[1].removesuffix(".py") if len(parts) > 1 else None
        for dep in _dependencies(path, modules) - ({"prl.cli"} if path == ROOT / LAUNCHER else set()):
            pkg = _package_of(dep)
            if pkg in (None, own) or (own == "cli" and dep == "prl.env"):
                continue
            why = None
            if pkg not in MAY_USE.get(own, set()):
                why = f"prl.{own} may not use prl.{pkg}"
            elif pkg in PACKAGES and len(dep.split(".")) > 2 and dep.split(".")[2] not in public[pkg]:
                why = f"{dep} is not in prl.{pkg}.PUBLIC"
            elif pkg == "experiments" and own in MAY_USE_IN_EXPERIMENTS and \
                    dep.removeprefix("prl.") not in MAY_USE_IN_EXPERIMENTS[own]:
                why = f"prl.{own} may use only {MAY_USE_IN_EXPERIMENTS[own]} of prl.experiments"
            if why:
                wrong.setdefault(str(path.relative_to(ROOT)), []).append(f"{dep}: {why}")
    assert wrong == {}, wrong


def test_nothing_imports_the_cli_and_the_model_names_no_prl_module_even_in_a_string():
    modules = _prl_modules()
    offenders = {str(p.relative_to(ROOT)): sorted(deps) for package in ("common", "world", "agent", "prl")
                 for p in (ROOT / package).rglob("*.py")
                 if "cli" not in p.relative_to(ROOT).parts and p != ROOT / LAUNCHER
                 and (deps := {d for d in _dependencies(p, modules)
                               if d.startswith("prl.cli") or package != "prl"})}
    assert offenders == {}, offenders


def test_the_public_env_imports_only_common_and_world():
    assert _imports(ROOT / "prl" / "env.py") <= {"__future__", "typing", "pettingzoo", "common", "world"}


def _module_graph() -> dict[str, set[str]]:
    """Every module of ours and the modules of ours it imports (anywhere in it, a function's body too)."""
    modules = {}
    for package in ("common", "world", "agent", "prl"):
        for p in (ROOT / package).rglob("*.py"):
            parts = p.relative_to(ROOT).with_suffix("").parts
            modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = p
    graph = {}
    for name, path in modules.items():
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                found |= {f"{node.module}.{a.name}" for a in node.names} & modules.keys() or {node.module}
        graph[name] = {m for m in found if m in modules and m != name}
    return graph


def import_circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import circles of `graph`, each as the modules around it (depth-first search, one circle per back edge)."""
    circles, state, path = [], dict.fromkeys(graph, 0), []       # 0 unseen, 1 on the path, 2 done

    def visit(module: str) -> None:
        state[module] = 1
        path.append(module)
        for dep in sorted(graph[module]):
            if state[dep] == 1:
                circles.append(path[path.index(dep):] + [dep])
            elif state[dep] == 0:
                visit(dep)
        path.pop()
        state[module] = 2

    for module in sorted(graph):
        if state[module] == 0:
            visit(module)
    return circles


def test_no_module_imports_itself_through_others():
    assert import_circles(_module_graph()) == []


def test_the_circle_finder_finds_a_circle():
    assert import_circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
