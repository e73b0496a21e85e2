"""The browser pages: server-rendered HTML on the same data as the JSON API.

Each page renders what it can on the server (counts, tables, lists) so it reads without
waiting for scripts; interactive pages embed their initial data as JSON (`page_data`, through
`|tojson`, which cannot close the `<script>` tag) for the modules in `static/`, which then talk
to `/api/...` and `POST /plan`. Pages only read, and every change goes through the JSON API,
except on /admin, whose forms post back to the page (app.routes.pages.admin).
GET /plan is the "Try it" page; POST /plan is the API's (app/routes/plan.py).
"""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.staticfiles import StaticFiles

from app.routes.pages import admin, domain, labeling, overview, review
from app.templating import STATIC_DIR

router = APIRouter(tags=["pages"], include_in_schema=False)
# The static files ride on this router so that including it is all an app needs.
router.mount("/static", StaticFiles(directory=str(STATIC_DIR)), name="static")
# `domain` first: its /tasks/new comes before overview's /tasks/{task_name}.
for module in (domain, overview, labeling, review, admin):
    router.include_router(module.router, include_in_schema=False)
