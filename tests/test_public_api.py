"""Public APIs go through `__all__`: every name one module imports from another production
module (controller/, simulator/) is in that module's `__all__`, or is a sub-module or a
package's re-export. So a module's `__all__` is its whole contract, and what is not in it is
internal (underscored, or free to change)."""

from __future__ import annotations

import ast
from pathlib import Path

from simulator.shared_data import REPO_ROOT

PRODUCTION = ("controller", "simulator")
IMPORTERS = (*PRODUCTION, "tests", "benchmarks")


def _module_path(module: str) -> Path | None:
    base = REPO_ROOT.joinpath(*module.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.exists():
            return candidate
    return None


def _declared(path: Path) -> set[str] | None:
    """The module's `__all__`, or None when it has none."""
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets
        ):
            return {ast.literal_eval(element) for element in node.value.elts}  # type: ignore[attr-defined]
    return None


def _from_production(node: ast.AST) -> bool:
    return (
        isinstance(node, ast.ImportFrom)
        and node.level == 0
        and node.module is not None
        and node.module.split(".")[0] in PRODUCTION
    )


def _imports() -> list[tuple[str, str, str]]:
    """(importing file, module, name) of every `from <production module> import <name>`."""
    found = []
    for root in IMPORTERS:
        for path in sorted((REPO_ROOT / root).rglob("*.py")):
            rel = path.relative_to(REPO_ROOT).as_posix()
            for node in ast.walk(ast.parse(path.read_text())):
                if _from_production(node):
                    assert isinstance(node, ast.ImportFrom) and node.module is not None
                    found += [(rel, node.module, alias.name) for alias in node.names]
    return found


def test_every_imported_public_name_is_in_its_modules_all() -> None:
    problems = []
    for importer, module, name in _imports():
        path = _module_path(module)
        if path is None or name.startswith("_") or _module_path(f"{module}.{name}") is not None:
            continue  # not ours, an internal a test reaches for, or a sub-module
        declared = _declared(path)
        if path.name == "__init__.py" and declared is None:
            continue  # a package face without __all__ hands on nothing of its own
        if declared is None or name not in declared:
            problems.append(f"{importer}: {module}.{name} is not in {module}.__all__")
    assert not problems, "\n".join(sorted(set(problems)))


def test_every_production_module_with_importers_declares_all() -> None:
    used = {module for _, module, name in _imports() if not name.startswith("_")}
    missing = [
        module
        for module in sorted(used)
        if (path := _module_path(module)) is not None
        and path.name != "__init__.py"
        and _declared(path) is None
    ]
    assert not missing, missing
