"""Small pieces: no function or method of the library, its benchmarks or its examples reaches
80 lines (its decorators and docstring included), so each reads as one step."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("aoi_opt", "baselines", "rl", "studies", "benchmarks", "examples")
LIMIT = 80


def long_functions(limit: int = LIMIT) -> list[tuple[int, str]]:
    """``(lines, "path:line name")`` of every function of ``limit`` lines or more, longest first."""
    found = []
    for folder in FOLDERS:
        for path in sorted((ROOT / folder).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    first = min([node.lineno] + [d.lineno for d in node.decorator_list])
                    lines = node.end_lineno - first + 1
                    if lines >= limit:
                        where = f"{path.relative_to(ROOT)}:{node.lineno} {node.name}"
                        found.append((lines, where))
    return sorted(found, reverse=True)


def test_every_function_is_under_80_lines():
    found = long_functions()
    assert not found, "functions of 80 lines or more:\n" + "\n".join(
        f"{n:4d}  {where}" for n, where in found
    )


if __name__ == "__main__":  # the longest ones, for planning a split
    for n, where in long_functions(limit=40)[:30]:
        print(f"{n:4d}  {where}")
