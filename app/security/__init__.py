"""Accounts, permissions and hostile-input defences (SECURITY.md says what and why).

- `principal`: who is calling, as a handler sees it.
- `passwords`: Argon2id hashing; `tokens`: signed session cookies and session-bound CSRF tokens.
- `accounts`: creating users and keys, logging in (rate-limited), looking callers up.
- `permissions`: THE permission matrix (role -> permissions, key scope -> permissions).
- `enforce`: what `app.deps.require` / `require_scope` call on every request.
- `headers`: the security-headers middleware (CSP without inline scripts, nosniff, frames).

Their tables are app.models.accounts.
"""
