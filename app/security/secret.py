"""The secret that signs session cookies and CSRF tokens.

Production: `AOGPLAN_SECRET_KEY` must be set to a long random value; a missing one, a short
one or a well-known placeholder is refused when the settings load, so the service never
starts with a secret an attacker can read in this repository (the failure of services that
shipped a default SECRET_KEY). Development and test: an empty secret means a random one,
made on the first start and kept in `<data_dir>/secret_key` (mode 0600), so that sessions
survive restarts and no two installations share a key.
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from app.config import Settings

MIN_SECRET_LENGTH = 32
PLACEHOLDERS = frozenset(
    {
        "",
        "changeme",
        "change-me",
        "secret",
        "development-only-insecure-secret",
        "please-change-this-secret-key",
        "your-secret-key",
        "insecure",
    }
)


def check_production_secret(secret: str) -> None:
    """Raise ValueError (naming the setting and how to fix it) for an unusable secret."""
    fix = (
        "set AOGPLAN_SECRET_KEY to a random value, e.g. the output of "
        "python -c 'import secrets; print(secrets.token_urlsafe(48))'"
    )
    if secret.strip().lower() in PLACEHOLDERS or "change" in secret.lower():
        raise ValueError(f"secret_key is missing or a placeholder in production; {fix}")
    if len(secret) < MIN_SECRET_LENGTH:
        raise ValueError(
            f"secret_key is {len(secret)} characters, at least {MIN_SECRET_LENGTH} are needed "
            f"in production; {fix}"
        )


def secret_file(settings: Settings) -> Path:
    return settings.data_dir / "secret_key"


def session_secret(settings: Settings) -> str:
    """The configured secret, or (outside production) the one kept in the data directory."""
    if settings.secret_key:
        return settings.secret_key
    if settings.environment == "production":  # the settings validator refuses this already
        raise ValueError("secret_key is required in production")
    path = secret_file(settings)
    try:
        return path.read_text().strip()
    except FileNotFoundError:
        pass
    path.parent.mkdir(parents=True, exist_ok=True)
    # Written whole under a temporary name, then linked into place: when two processes start
    # at once, one link wins and the other reads the winner's complete value.
    temp = path.with_name(f".secret_key.{os.getpid()}.{secrets.token_hex(4)}")
    fd = os.open(temp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as handle:
        handle.write(secrets.token_urlsafe(48))
        handle.flush()
        os.fsync(handle.fileno())
    try:
        os.link(temp, path)
    except FileExistsError:
        pass
    finally:
        temp.unlink()
    return path.read_text().strip()
