"""The service's layout: no import cycle in app/, and a function-local import only where a heavy
import (torch, Alembic, the web stack) is deferred on purpose, with a comment saying so."""

from __future__ import annotations

from pathlib import Path

from layout_helpers import import_cycles, import_graph, unexplained_local_imports

APP = Path(__file__).resolve().parent.parent / "app"


def test_app_has_no_import_cycle() -> None:
    cycles = import_cycles(import_graph(APP))
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_function_local_imports_say_why_they_are_deferred() -> None:
    unexplained = unexplained_local_imports(APP)
    assert not unexplained, "function-local imports without a reason:\n" + "\n".join(unexplained)
