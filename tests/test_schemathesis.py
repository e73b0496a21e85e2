"""Schemathesis against the app's own OpenAPI spec: every operation, a bounded number of
generated requests each (valid and invalid), twice: authenticated as a program would be (an
api-scope key; an admin session for what keys may not do: people, keys, the domain, the
deletions log), and as a signed-in person (an admin's session cookie with its CSRF token).
Zero 5xx, zero responses outside their documented status codes, content types and schemas,
and invalid input always refused.

It runs on a database of its own (a fresh file, tiny models, no in-process worker): the jobs
it queues are never run, and nobody's data is touched.

A real uvicorn server on loopback answers, so the whole stack (middleware, limits, error
handlers) is what is tested. `SCHEMATHESIS_EXAMPLES` is not read: the bound is fixed here.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
import schemathesis
from api_helpers import make_settings, prepare_database, register_model, uvicorn_server
from hypothesis import HealthCheck, settings
from schemathesis import checks as st_checks
from security_helpers import add_key, add_user, session_cookie

from app.main import create_app

pytestmark = pytest.mark.slow

MAX_EXAMPLES = 10
# The spec is the app's own; building the app does not start it (no database is touched).
_SPEC_APP = create_app(make_settings(Path(tempfile.mkdtemp(prefix="aogplan-spec-"))))
schema = schemathesis.openapi.from_dict(_SPEC_APP.openapi())
ADMIN_PATHS = ("/api/users", "/api/keys", "/api/domain", "/api/deletions")
# Documented: an invalid item of a batch gets its own 422 in `results`, an invalid row or
# element of an import file its own entry in `rejected`, and the request still answers 200
# (tests/test_api_plan.py, test_import_export.py and test_import_hardening.py check them).
PER_ITEM_ERRORS = ("/plan/batch", "/api/import/jsonl", "/api/import/coco")
CHECKS = [
    st_checks.not_a_server_error,
    st_checks.status_code_conformance,
    st_checks.content_type_conformance,
    st_checks.response_schema_conformance,
    st_checks.negative_data_rejection,
]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    app_settings = make_settings(tmp_path_factory.mktemp("fuzz"))
    prepare_database(app_settings)
    # Tiny untrained models, so that /plan and /readyz answer 200 rather than 503.
    register_model(app_settings, "action_lstm")
    register_model(app_settings, "aog_lstm")
    add_user(app_settings, "root", "admin")
    key = add_key(app_settings, "api")
    cookie, csrf = session_cookie(app_settings, "root")
    admin = {"Cookie": f"aogplan_session={cookie}", "X-CSRF-Token": csrf}
    with uvicorn_server(app_settings) as base:
        yield base, {"Authorization": f"Bearer {key}"}, admin


@schema.parametrize()
@settings(
    max_examples=MAX_EXAMPLES,
    deadline=None,
    derandomize=True,  # the same requests every run: a failure here is reproducible
    suppress_health_check=list(HealthCheck),
)
def test_the_api_keeps_its_own_contract(case, server) -> None:
    base, key_headers, admin_headers = server
    admin = case.path.startswith(ADMIN_PATHS) or (
        case.path.startswith("/api/tasks") and case.method.upper() != "GET"
    )
    _check(case, base, dict(admin_headers if admin else key_headers))


@schema.parametrize()
@settings(
    max_examples=MAX_EXAMPLES,
    deadline=None,
    derandomize=True,
    suppress_health_check=list(HealthCheck),
)
def test_the_api_keeps_its_own_contract_for_a_signed_in_person(case, server) -> None:
    base, _, admin_headers = server
    _check(case, base, dict(admin_headers))


def _check(case, base: str, headers: dict[str, str]) -> None:  # type: ignore[no-untyped-def]
    response = case.call(base_url=base, headers=headers, timeout=30)
    checks = CHECKS
    if case.path in PER_ITEM_ERRORS:
        checks = [c for c in CHECKS if c is not st_checks.negative_data_rejection]
    case.validate_response(response, checks=checks, headers=headers)
