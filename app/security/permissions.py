"""THE permission matrix: which role and which API-key scope may do what.

Routes declare a permission (`app.deps.require("annotate")`) or a scope
(`app.deps.require_scope("plan")`); this module is the single source that maps callers to
them. SECURITY.md prints the same table, and tests/test_permissions.py checks both that the
document lists exactly this and that every route of the app behaves accordingly.
"""

from __future__ import annotations

from typing import Final

# `plan` is the scope of POST /plan (app.deps.require_scope); the rest are app.deps.Permission.
PERMISSIONS: Final = ("plan", "read", "annotate", "review", "jobs", "models", "domain", "admin")

ROLE_PERMISSIONS: Final[dict[str, frozenset[str]]] = {
    # Everything, including people and keys.
    "admin": frozenset(PERMISSIONS),
    # Scenes, objects and or-node annotations.
    "annotator": frozenset({"plan", "read", "annotate"}),
    # Review generated samples (accept / correct / reject), and annotate.
    "reviewer": frozenset({"plan", "read", "annotate", "review"}),
}

# What an API key may do. `plan`: POST /plan and /plan/batch only. `api`: the REST API as a
# program would use it (and /plan); never people, keys or the domain.
SCOPE_PERMISSIONS: Final[dict[str, frozenset[str]]] = {
    "plan": frozenset({"plan"}),
    "api": frozenset({"plan", "read", "annotate", "review", "jobs", "models"}),
}

# Routes anyone may call without signing in: liveness, the login form itself, static files,
# the API's own description. The route-walking test fails on any other route without a check.
PUBLIC_PATHS: Final = frozenset(
    {
        "/healthz",
        "/readyz",
        "/login",
        "/static",
        "/docs",
        "/docs/oauth2-redirect",
        "/redoc",
        "/openapi.json",
    }
)
