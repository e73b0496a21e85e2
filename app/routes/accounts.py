"""People and API keys (admin only): /api/users and /api/keys (the /admin page is
app.routes.pages.admin).

A new key is shown exactly once, in the response that created it; the database keeps only its
sha256, so a leaked backup or a filter on the keys table yields nothing usable. Password
hashes never leave the server: no schema here has a field for them.
"""

from __future__ import annotations

import datetime as dt
from typing import Any, Literal

from fastapi import APIRouter, Depends, Request
from pydantic import BaseModel, ConfigDict, Field
from starlette.concurrency import run_in_threadpool

from app.deps import DatabaseDep, ReadSessionDep, SessionDep, require
from app.errors import ApiError, invalid
from app.models import ApiKey, User
from app.schemas import ErrorResponse
from app.security import accounts
from app.security.enforce import caller_of

router = APIRouter(tags=["accounts"], dependencies=[Depends(require("admin"))])

Role = Literal["admin", "annotator", "reviewer"]
KeyScope = Literal["plan", "api"]
NOT_FOUND = {404: {"model": ErrorResponse, "description": "No such user or key."}}
INVALID = {422: {"model": ErrorResponse, "description": "A bad name, role or password."}}


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class UserCreate(Strict):
    username: str = Field(min_length=1, max_length=64, examples=["ada"])
    password: str = Field(min_length=1, max_length=1024)
    role: Role


class UserUpdate(Strict):
    role: Role | None = None
    active: bool | None = None
    password: str | None = Field(default=None, min_length=1, max_length=1024)


class UserPublic(BaseModel):
    username: str
    role: str
    active: bool
    created_at: dt.datetime


class UsersPublic(BaseModel):
    data: list[UserPublic]
    count: int


class KeyCreate(Strict):
    scope: KeyScope
    name: str = Field(default="", max_length=100, examples=["kitchen robot"])


class KeyPublic(BaseModel):
    id: int
    name: str
    prefix: str
    scope: str
    created_by: str
    created_at: dt.datetime
    revoked_at: dt.datetime | None


class KeyCreated(KeyPublic):
    key: str = Field(description="The key itself: shown only in this response, never again.")


class KeysPublic(BaseModel):
    data: list[KeyPublic]
    count: int


def user_public(user: User) -> dict[str, Any]:
    return {
        "username": user.username,
        "role": user.role,
        "active": user.active,
        "created_at": user.created_at,
    }


def key_public(key: ApiKey) -> dict[str, Any]:
    return {
        "id": key.id,
        "name": key.name,
        "prefix": key.prefix,
        "scope": key.scope,
        "created_by": key.created_by,
        "created_at": key.created_at,
        "revoked_at": key.revoked_at,
    }


def _user(session: Any, username: str) -> User:
    user = accounts.get_user(session, username)
    if user is None:
        raise ApiError(404, f"no user {username[:80]!r}")
    return user


# --- users ------------------------------------------------------------------------------------


@router.get("/api/users", response_model=UsersPublic)
def list_users(session: ReadSessionDep) -> dict[str, Any]:
    """Every account with its role and whether it may sign in."""
    data = [user_public(u) for u in accounts.list_users(session)]
    return {"data": data, "count": len(data)}


@router.post(
    "/api/users",
    status_code=201,
    response_model=UserPublic,
    responses={**INVALID, 409: {"model": ErrorResponse, "description": "The name is taken."}},
)
def create_user(body: UserCreate, session: SessionDep) -> dict[str, Any]:
    """A new account (the password: at least 10 characters)."""
    try:
        user = accounts.create_user(session, body.username, body.password, body.role)
    except ValueError as exc:
        field = "password" if "password" in str(exc) else "username"
        status = 409 if "already exists" in str(exc) else 422
        if status == 409:
            raise ApiError(409, str(exc)) from None
        raise invalid(["body", field], str(exc)) from None
    return user_public(user)


@router.patch(
    "/api/users/{username}",
    response_model=UserPublic,
    responses={**NOT_FOUND, **INVALID, 409: {"model": ErrorResponse}},
)
def update_user(username: str, body: UserUpdate, session: SessionDep) -> dict[str, Any]:
    """Change a role, disable or enable an account, or set a new password (ends its sessions)."""
    user = _user(session, username)
    demoted = body.role is not None and body.role != "admin"
    disabled = body.active is False
    if user.role == "admin" and (demoted or disabled) and accounts.count_admins(session) <= 1:
        raise ApiError(409, f"{user.username!r} is the last active admin; make another first")
    if body.password is not None:
        try:
            accounts.set_password(session, user, body.password)
        except ValueError as exc:
            raise invalid(["body", "password"], str(exc)) from None
    if body.role is not None:
        user.role = body.role
    if body.active is not None:
        accounts.set_active(session, user, body.active)
    return user_public(user)


# --- API keys ---------------------------------------------------------------------------------


@router.get("/api/keys", response_model=KeysPublic)
def list_keys(session: ReadSessionDep) -> dict[str, Any]:
    """Every key (prefix, scope, who made it, whether revoked); never the keys themselves."""
    data = [key_public(k) for k in accounts.list_api_keys(session)]
    return {"data": data, "count": len(data)}


@router.post("/api/keys", status_code=201, response_model=KeyCreated, responses=INVALID)
async def create_key(body: KeyCreate, request: Request, database: DatabaseDep) -> dict[str, Any]:
    """A new key with a scope: `plan` (POST /plan only) or `api` (the REST API). Shown once."""
    caller = await caller_of(request)

    def make() -> dict[str, Any]:
        with database.transaction() as session:
            key, raw = accounts.create_api_key(session, body.scope, body.name, caller.name)
            return {**key_public(key), "key": raw}

    return await run_in_threadpool(make)


@router.post("/api/keys/{key_id}/revoke", response_model=KeyPublic, responses=NOT_FOUND)
def revoke_key(key_id: int, session: SessionDep) -> dict[str, Any]:
    """Revoke a key: refused from its next request on (idempotent)."""
    try:
        return key_public(accounts.revoke_api_key(session, key_id))
    except LookupError as exc:
        raise ApiError(404, str(exc)) from None
