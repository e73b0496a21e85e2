"""No server-side fetching of user-given URLs (SSRF): imports take files. The service's code
imports no HTTP client at all; whoever adds one meets this test, and SECURITY.md's rule that
such a fetch must refuse private, loopback and link-local addresses."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FETCHERS = {"urllib.request", "httpx", "requests", "aiohttp", "urllib3", "http.client", "pycurl"}


def test_the_service_imports_no_http_client() -> None:
    found = []
    for path in sorted([*(ROOT / "app").rglob("*.py"), *(ROOT / "ml").rglob("*.py")]):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            for name in names:
                if any(name == f or name.startswith(f + ".") for f in FETCHERS):
                    found.append(f"{path.relative_to(ROOT)}: {name}")
    assert found == [], "an HTTP client in the service (SSRF risk; see SECURITY.md): " + str(found)
