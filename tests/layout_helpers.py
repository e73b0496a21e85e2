"""What the layout tests of app/ and ml/ share: a package's import graph, its cycles, and its
function-local imports that give no reason for being deferred."""

from __future__ import annotations

import ast
from pathlib import Path


def module_name(package_dir: Path, path: Path) -> str:
    parts = path.relative_to(package_dir.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def sources(package_dir: Path) -> dict[str, ast.Module]:
    """Every module of the package, by dotted name, parsed."""
    return {
        module_name(package_dir, p): ast.parse(p.read_text())
        for p in sorted(package_dir.rglob("*.py"))
    }


def _outside_functions(node: ast.AST) -> list[ast.AST]:
    """`node` and what it contains, except the bodies of functions (run later, if ever)."""
    if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
        return []
    return [node] + [n for child in ast.iter_child_nodes(node) for n in _outside_functions(child)]


def _imported_at_import_time(tree: ast.Module) -> list[str]:
    """Modules a module imports when it is imported (functions and TYPE_CHECKING excluded)."""
    names: list[str] = []
    for statement in tree.body:
        if isinstance(statement, ast.If) and "TYPE_CHECKING" in ast.unparse(statement.test):
            continue
        for node in _outside_functions(statement):
            if isinstance(node, ast.Import):
                names += [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                names += [node.module] + [f"{node.module}.{a.name}" for a in node.names]
    return names


def import_graph(package_dir: Path) -> dict[str, set[str]]:
    """module -> the package's modules that importing it runs."""
    trees = sources(package_dir)
    graph: dict[str, set[str]] = {}
    for name, tree in trees.items():
        found = set()
        for imported in _imported_at_import_time(tree):
            parts = imported.split(".")
            # Importing a.b.c runs a and a.b first (their __init__).
            for end in range(1, len(parts) + 1):
                if ".".join(parts[:end]) in trees:
                    found.add(".".join(parts[:end]))
        graph[name] = found - {name}
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    cycles: list[list[str]] = []
    done: set[str] = set()

    def visit(name: str, path: list[str]) -> None:
        if name in path:
            cycles.append(path[path.index(name) :] + [name])
            return
        if name in done:
            return
        for imported in sorted(graph[name]):
            # A package's __init__ importing its own submodules is not a cycle.
            if not imported.startswith(name + "."):
                visit(imported, path + [name])
        done.add(name)

    for name in sorted(graph):
        visit(name, [])
    return cycles


def unexplained_local_imports(package_dir: Path) -> list[str]:
    """`file:line: import` for each function-local import with no comment on its line, on the
    line above, or above the block of imports it belongs to."""
    unexplained = []
    for path in sorted(package_dir.rglob("*.py")):
        lines = path.read_text().splitlines()
        for fn in ast.walk(ast.parse("\n".join(lines))):
            if not isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            for node in ast.walk(fn):
                if not isinstance(node, ast.Import | ast.ImportFrom):
                    continue
                here, above = lines[node.lineno - 1], lines[node.lineno - 2].strip()
                block = node.lineno - 2
                while block > 0 and (
                    lines[block].strip().startswith(("from ", "import ", ")"))
                    or not lines[block].strip()
                ):
                    block -= 1
                if "#" not in here and not above.startswith("#") and "#" not in lines[block]:
                    where = path.relative_to(package_dir.parent)
                    unexplained.append(f"{where}:{node.lineno}: {here.strip()}")
    return sorted(set(unexplained))
