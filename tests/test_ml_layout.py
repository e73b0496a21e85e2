"""The method's layout: ml/ never imports app/, has no import cycle, and defers an import
inside a function only with a comment saying why."""

from __future__ import annotations

import ast
from pathlib import Path

from layout_helpers import import_cycles, import_graph, sources, unexplained_local_imports

ML = Path(__file__).resolve().parent.parent / "ml"


def test_ml_never_imports_app() -> None:
    offenders = []
    for name, tree in sources(ML).items():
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
    cycles = import_cycles(import_graph(ML))
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_function_local_imports_say_why() -> None:
    unexplained = unexplained_local_imports(ML)
    assert not unexplained, "function-local imports without a reason:\n" + "\n".join(unexplained)
