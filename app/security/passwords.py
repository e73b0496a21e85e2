"""Password hashing with Argon2id (argon2-cffi): the stored form is the PHC string
`$argon2id$v=19$m=...,t=...,p=...$salt$hash`, so parameters can be raised later and old
hashes still verify (and are re-hashed on the next login, see `needs_rehash`).
"""

from __future__ import annotations

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError, VerifyMismatchError

# OWASP's Argon2id baseline (m=19 MiB, t=2, p=1): tens of milliseconds per hash on one core,
# so a login stays quick on a 2-core machine under training load, while each guess offline
# still costs 19 MiB of memory. Old hashes with other parameters keep verifying.
_hasher = PasswordHasher(time_cost=2, memory_cost=19_456, parallelism=1)

MIN_PASSWORD_LENGTH = 10
MAX_PASSWORD_LENGTH = 1024  # hashing a megabyte password is a cheap denial of service


def check_password_policy(password: str) -> None:
    """A ValueError naming what is wrong with a new password (length only; NIST 800-63B)."""
    if len(password) < MIN_PASSWORD_LENGTH:
        raise ValueError(
            f"password too short: {len(password)} characters, at least {MIN_PASSWORD_LENGTH}"
        )
    if len(password) > MAX_PASSWORD_LENGTH:
        raise ValueError(f"password too long: at most {MAX_PASSWORD_LENGTH} characters")


def hash_password(password: str) -> str:
    return _hasher.hash(password)


def verify_password(stored_hash: str, password: str) -> bool:
    """True when `password` matches; False for a mismatch or a malformed stored hash."""
    if len(password) > MAX_PASSWORD_LENGTH:
        return False
    try:
        return _hasher.verify(stored_hash, password)
    except (VerifyMismatchError, VerificationError, InvalidHashError):
        return False


def needs_rehash(stored_hash: str) -> bool:
    try:
        return _hasher.check_needs_rehash(stored_hash)
    except InvalidHashError:
        return True


# Verified against when the username is unknown, so that a login for a missing account takes
# as long as one for a real account (no user enumeration by timing).
DUMMY_HASH = _hasher.hash("not-a-password-of-anyone")
