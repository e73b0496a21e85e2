"""The method's layout: ml/ never imports app/, has no import cycle, and defers an import
inside a function only with a comment saying why."""

from __future__ import annotations

import ast
from pathlib import Path

ML = Path(__file__).resolve().parent.parent / "ml"


def _module_name(path: Path) -> str:
    parts = path.relative_to(ML.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _top_level_imports(tree: ast.Module) -> list[str]:
    """Modules imported when the module is (functions and TYPE_CHECKING blocks excluded)."""
    names: list[str] = []
    for node in tree.body:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            continue
        for n in ast.walk(node) if not isinstance(node, ast.FunctionDef | ast.ClassDef) else []:
            if isinstance(n, ast.Import):
                names += [a.name for a in n.names]
            elif isinstance(n, ast.ImportFrom) and n.module and not n.level:
                names += [n.module] + [f"{n.module}.{a.name}" for a in n.names]
    return names


def _sources() -> dict[str, ast.Module]:
    return {_module_name(p): ast.parse(p.read_text()) for p in sorted(ML.rglob("*.py"))}


def test_ml_never_imports_app() -> None:
    offenders = []
    for name, tree in _sources().items():
        for node in ast.walk(tree):
            module = ""
            if isinstance(node, ast.ImportFrom) and node.module:
                module = node.module
            elif isinstance(node, ast.Import):
                module = node.names[0].name
            if module == "app" or module.startswith("app."):
                offenders.append(f"{name}: {module}")
    assert not offenders, offenders


def test_ml_has_no_import_cycle() -> None:
    trees = _sources()
    known = set(trees)
    graph: dict[str, set[str]] = {}
    for name, tree in trees.items():
        found = set()
        for imported in _top_level_imports(tree):
            parts = imported.split(".")
            # importing a.b.c runs a and a.b first (their __init__)
            for end in range(1, len(parts) + 1):
                if ".".join(parts[:end]) in known:
                    found.add(".".join(parts[:end]))
        graph[name] = found - {name}
    cycles: list[list[str]] = []

    def visit(name: str, path: list[str], done: set[str]) -> None:
        if name in path:
            cycles.append(path[path.index(name) :] + [name])
            return
        if name in done:
            return
        for imported in sorted(graph[name]):
            if not imported.startswith(name + "."):  # a package importing its own submodule
                visit(imported, path + [name], done)
        done.add(name)

    done: set[str] = set()
    for name in sorted(graph):
        visit(name, [], done)
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_function_local_imports_say_why() -> None:
    unexplained = []
    for path in sorted(ML.rglob("*.py")):
        lines = path.read_text().splitlines()
        for fn in ast.walk(ast.parse("\n".join(lines))):
            if not isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            for node in ast.walk(fn):
                if not isinstance(node, ast.Import | ast.ImportFrom):
                    continue
                # The comment is on the line or above the block of imports it opens.
                row = node.lineno - 1
                while row > 0 and (
                    lines[row - 1].strip().startswith(("from ", "import "))
                    or not lines[row - 1].strip()
                ):
                    row -= 1
                if "#" not in lines[node.lineno - 1] and not lines[row - 1].strip().startswith("#"):
                    unexplained.append(f"{path.relative_to(ML.parent)}:{node.lineno}")
    assert not unexplained, "function-local imports without a reason: " + ", ".join(unexplained)
