"""Accounts, permissions and hostile-input defences (issue 6; SECURITY.md says what and why).

- `tables`: users, login sessions, API keys, login attempts (the 0002 revision).
- `passwords`: Argon2id hashing; `tokens`: signed session cookies and session-bound CSRF tokens.
- `accounts`: creating users and keys, logging in (rate-limited), looking callers up.
- `permissions`: THE permission matrix (role -> permissions, key scope -> permissions).
- `enforce`: what `app.deps.require` / `require_scope` call on every request.
- `headers`: the security-headers middleware (CSP without inline scripts, nosniff, frames).

This package imports nothing at import time so that app.models can pull in `tables`.
"""
