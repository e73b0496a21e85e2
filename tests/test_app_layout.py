"""The service's layout: no import cycle in app/, and a function-local import only where a heavy
import (torch, Alembic, the web stack) is deferred on purpose, with a comment saying so."""

from __future__ import annotations

import ast
from pathlib import Path

APP = Path(__file__).resolve().parent.parent / "app"


def _module_name(path: Path) -> str:
    parts = path.relative_to(APP.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_type_checking(node: ast.stmt) -> bool:
    return isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)


def _outside_functions(node: ast.AST) -> list[ast.AST]:
    """`node` and what it contains, except the bodies of functions (run later, if ever)."""
    if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
        return []
    return [node] + [n for child in ast.iter_child_nodes(node) for n in _outside_functions(child)]


def _imports(tree: ast.Module, known: set[str]) -> set[str]:
    """The app modules a module imports when it is imported (TYPE_CHECKING blocks excluded)."""
    found: set[str] = set()
    for statement in tree.body:
        if _is_type_checking(statement):
            continue
        for node in _outside_functions(statement):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            for name in names:
                parts = name.split(".")
                for end in range(len(parts), 0, -1):
                    if ".".join(parts[:end]) in known:
                        found.add(".".join(parts[:end]))
                        break
    return found


def _function_local_imports(tree: ast.Module) -> list[ast.stmt]:
    local: list[ast.stmt] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            local += [n for n in ast.walk(node) if isinstance(n, ast.Import | ast.ImportFrom)]
    return local


def test_app_has_no_import_cycle() -> None:
    sources = {_module_name(p): p for p in APP.rglob("*.py")}
    trees = {name: ast.parse(path.read_text()) for name, path in sources.items()}
    graph = {name: _imports(tree, set(sources)) - {name} for name, tree in trees.items()}

    cycles: list[list[str]] = []

    def visit(name: str, path: list[str], done: set[str]) -> None:
        if name in path:
            cycles.append(path[path.index(name) :] + [name])
            return
        if name in done:
            return
        for imported in sorted(graph[name]):
            # A package's __init__ importing its own submodules is not a cycle.
            if not imported.startswith(name + "."):
                visit(imported, path + [name], done)
        done.add(name)

    done: set[str] = set()
    for name in sorted(graph):
        visit(name, [], done)
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_function_local_imports_say_why_they_are_deferred() -> None:
    unexplained = []
    for path in sorted(APP.rglob("*.py")):
        lines = path.read_text().splitlines()
        for node in _function_local_imports(ast.parse("\n".join(lines))):
            here, above = lines[node.lineno - 1], lines[node.lineno - 2].strip()
            # The comment is on the line, on the line above, or above the block of imports.
            block = node.lineno - 2
            while (
                block > 0
                and lines[block].strip().startswith(("from ", "import ", ")"))
                or (block > 0 and not lines[block].strip())
            ):
                block -= 1
            if "#" not in here and not above.startswith("#") and "#" not in lines[block]:
                unexplained.append(f"{path.relative_to(APP.parent)}:{node.lineno}: {here.strip()}")
    assert not unexplained, "function-local imports without a reason:\n" + "\n".join(unexplained)
