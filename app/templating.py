"""The Jinja2 environment of the browser pages and the mount of their static files.

Templates live in `templates/` (autoescaped: user data is never marked safe; data for the
page's scripts goes through `|tojson` into `<script type="application/json">`, which cannot
close the tag). Static files live in `static/` and are served under `/static`.
"""

from __future__ import annotations

from typing import Any

from fastapi import Request
from fastapi.responses import HTMLResponse
from fastapi.templating import Jinja2Templates

from app.resources import STATIC_DIR, TEMPLATES_DIR

templates = Jinja2Templates(directory=str(TEMPLATES_DIR))
# Autoescape every template whatever its extension: the pages hold user-written labels.
templates.env.autoescape = True
templates.env.trim_blocks = True
templates.env.lstrip_blocks = True


def _static_version() -> str:
    """A token that changes when any static file changes, so browsers never run stale JS."""
    try:
        newest = max(p.stat().st_mtime_ns for p in STATIC_DIR.rglob("*") if p.is_file())
    except ValueError:
        return "0"
    return format(newest // 1_000_000, "x")


STATIC_VERSION = _static_version()


def static_url(path: str) -> str:
    """The URL of a static file, with a version query so a new release is never cached stale."""
    return f"/static/{path}?v={STATIC_VERSION}"


templates.env.globals["static_url"] = static_url


def csrf_token_for(request: Request) -> str:
    """The CSRF token the page's scripts send back; empty until the security layer sets one."""
    token = getattr(request.state, "csrf_token", "") if hasattr(request, "state") else ""
    return token or ""


def render(
    request: Request, name: str, context: dict[str, Any] | None = None, status_code: int = 200
) -> HTMLResponse:
    """Render a page template with what every page needs (the CSRF token, the active nav)."""
    user = getattr(request.state, "user", None)
    ctx: dict[str, Any] = {"csrf_token": csrf_token_for(request), "user": user}
    ctx.update(context or {})
    # Scripts name the person in what they save (annotator, reviewer).
    ctx["page_data"] = {**ctx.get("page_data", {}), "user": getattr(user, "name", "") or ""}
    return templates.TemplateResponse(request, name, ctx, status_code=status_code)
