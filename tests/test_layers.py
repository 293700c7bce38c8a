"""The layer contract: imports run one way, ``studies -> rl, baselines -> aoi_opt``.

Every ``import`` statement of every module is read with :mod:`ast` (those inside functions
too, since a lazy import is still a dependency), so the contract needs no package installed.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("aoi_opt", "baselines", "rl", "studies")
#: Package -> the packages of this project it must never import.
FORBIDDEN = {
    "aoi_opt": {"baselines", "rl", "studies"},
    "baselines": {"rl", "studies"},
    "rl": {"baselines", "studies"},
    "studies": set(),
}


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(path: Path) -> set[str]:
    """Absolute names of every module that ``path`` imports, at any depth of its code."""
    module = _module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against this module's package
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            found.add(name)
            found.update(f"{name}.{alias.name}" for alias in node.names)
    return found


def _sources(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("package", PACKAGES)
def test_imports_run_one_way(package):
    leaks = [
        f"{path.relative_to(ROOT)} imports {name}"
        for path in _sources(package)
        for name in sorted(imported_modules(path))
        if name.split(".")[0] in FORBIDDEN[package]
    ]
    assert not leaks, "layer contract broken:\n" + "\n".join(leaks)


def _graph() -> dict[str, set[str]]:
    modules = {_module_name(p): p for pkg in PACKAGES for p in _sources(pkg)}
    return {
        name: {m for m in imported_modules(path) if m in modules and m != name}
        for name, path in modules.items()
    }


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle among the project's modules, or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return path[path.index(nxt) :] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_no_import_circle():
    """No module imports itself through others (a package importing its own modules aside)."""
    graph = _graph()
    for name, deps in graph.items():  # a package's __init__ re-exports its modules: not a circle
        graph[name] = {d for d in deps if not d.startswith(name + ".")}
    cycle = _cycle(graph)
    assert cycle is None, "import circle: " + " -> ".join(cycle)


def _fresh(code: str) -> str:
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    ).stdout.strip()


def test_import_aoi_opt_stays_light():
    """``import aoi_opt`` loads neither the environments' libraries nor scipy's solvers."""
    heavy = ("gymnasium", "pettingzoo", "scipy", "torch", "matplotlib", "aoi_opt.envs")
    loaded = _fresh(f"import sys, aoi_opt; print([m for m in {heavy!r} if m in sys.modules])")
    assert loaded == "[]"


@pytest.mark.parametrize("order", ["aoi_opt, gymnasium", "gymnasium, aoi_opt"])
def test_env_id_registered_in_either_import_order(order):
    code = (
        f"import {order}; env = gymnasium.make('aoi_opt/UAVSwarm-v1', scenario='tiny');"
        " print(type(env.unwrapped).__name__)"
    )
    assert _fresh(code) == "UAVSwarmEnv"


def test_no_private_name_crosses_modules():
    """A module uses another module's ``_private`` helpers only by making them public."""
    found = []
    for package in PACKAGES:
        for path in _sources(package):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.ImportFrom) and node.module != "__future__":
                    names = [a.name for a in node.names]
                    found += [
                        f"{path.relative_to(ROOT)}: {n}"
                        for n in names
                        if n.startswith("_") and not n.startswith("__")
                    ]
    assert not found, "private names imported:\n" + "\n".join(found)


def test_env_id_registered_after_a_probe_for_gymnasium():
    """Libraries probe with ``importlib.util.find_spec``; the id must still register."""
    code = (
        "import importlib.util, aoi_opt; assert importlib.util.find_spec('gymnasium');"
        " import gymnasium; print('aoi_opt/UAVSwarm-v1' in gymnasium.registry)"
    )
    assert _fresh(code) == "True"
