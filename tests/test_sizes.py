"""Module and function sizes: no production module over 400 lines and no function over 60
(`make check` runs this). The lists below are for exceptions, with the size each has as its
ceiling: an entry may shrink but never grow, and one that has come under the limit must
leave the list. Both are empty: every module and function is within the limits."""

from __future__ import annotations

import ast
from pathlib import Path

from simulator.shared_data import REPO_ROOT

MAX_MODULE_LINES = 400
MAX_FUNCTION_LINES = 60
PRODUCTION = ("controller", "simulator")
MODULES_STILL_OVER: dict[str, int] = {}
FUNCTIONS_STILL_OVER: dict[str, int] = {}


def _modules() -> list[Path]:
    return sorted(p for root in PRODUCTION for p in (REPO_ROOT / root).rglob("*.py"))


def _name(path: Path) -> str:
    return path.relative_to(REPO_ROOT).as_posix()


def _functions(path: Path) -> dict[str, int]:
    tree = ast.parse(path.read_text())
    return {
        f"{_name(path)}:{node.name}": node.end_lineno - node.lineno + 1
        for node in ast.walk(tree)
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.end_lineno
    }


def _judge(sizes: dict[str, int], still_over: dict[str, int], limit: int) -> list[str]:
    problems = []
    for name, size in sizes.items():
        ceiling = still_over.get(name, limit)
        if size > ceiling:
            problems.append(f"{name}: {size} lines (at most {ceiling})")
    for name in still_over:
        if sizes.get(name, 0) <= limit:
            problems.append(f"{name}: now within {limit} lines, take it off the list")
    return problems


def test_no_production_module_grows_past_its_limit() -> None:
    sizes = {_name(p): p.read_text().count("\n") for p in _modules()}
    problems = _judge(sizes, MODULES_STILL_OVER, MAX_MODULE_LINES)
    assert not problems, problems


def test_no_function_grows_past_its_limit() -> None:
    sizes: dict[str, int] = {}
    for path in _modules():
        sizes.update(_functions(path))
    problems = _judge(sizes, FUNCTIONS_STILL_OVER, MAX_FUNCTION_LINES)
    assert not problems, problems
