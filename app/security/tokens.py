"""Random tokens, their digests, and the HMAC signatures of session cookies and CSRF tokens.

The session cookie is `<token>.<hmac>`: the token is 32 random bytes (the database holds only
its sha256), the HMAC (sha256, keyed with the settings' secret) lets the service refuse a forged
or tampered cookie without touching the database, and rotating the secret signs everyone out.
The CSRF token is an HMAC of the session token: bound to that session, useless for another,
and never stored.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets

API_KEY_PREFIX = "aog_"


def new_token() -> str:
    return secrets.token_urlsafe(32)


def digest(token: str) -> str:
    """sha256 hex: enough for 256-bit random tokens (no salt or slow hash needed)."""
    return hashlib.sha256(token.encode()).hexdigest()


def _mac(secret: str, purpose: str, value: str) -> str:
    key = hashlib.sha256(f"{purpose}:{secret}".encode()).digest()
    return hmac.new(key, value.encode(), hashlib.sha256).hexdigest()


def sign_session(secret: str, token: str) -> str:
    return f"{token}.{_mac(secret, 'session', token)}"


def unsign_session(secret: str, cookie: str) -> str | None:
    """The token inside a session cookie, or None when the signature does not match."""
    token, sep, mac = cookie.rpartition(".")
    if not sep or not token or len(cookie) > 200:
        return None
    if not same(mac, _mac(secret, "session", token)):
        return None
    return token


def csrf_token(secret: str, session_token: str) -> str:
    return _mac(secret, "csrf", session_token)


def csrf_matches(secret: str, session_token: str, presented: str | None) -> bool:
    if not presented:
        return False
    return same(presented, csrf_token(secret, session_token))


def same(presented: str, expected: str) -> bool:
    """Constant-time equality of a value a client sent and the one expected. As bytes:
    `hmac.compare_digest` raises on a str that is not ASCII, and a client may send any."""
    return hmac.compare_digest(presented.encode("utf-8", "surrogatepass"), expected.encode())


def new_api_key() -> str:
    return API_KEY_PREFIX + secrets.token_urlsafe(32)
