"""Security headers on every response (a pure ASGI middleware, so streaming is untouched).

The Content-Security-Policy lets scripts come only from this origin's files (`script-src
'self'`, no 'unsafe-inline', no eval): even if some user text escaped the templates, a browser
would not run it. Styles allow inline attributes (progress bars set a width); styles cannot
run code. Framing is refused (clickjacking), MIME sniffing is off (an upload can never be
reinterpreted as HTML), referrers stay on this site.

The API docs (/docs, /redoc) are FastAPI's pages: they load Swagger UI / ReDoc from a CDN and
start it with one inline script of FastAPI's own (no user data). Their policy allows that CDN
and that exact script by its sha256 hash, computed from the response itself.
"""

from __future__ import annotations

import base64
import hashlib
import re

from starlette.types import ASGIApp, Message, Receive, Scope, Send

CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data: blob:; font-src 'self'; connect-src 'self'; object-src 'none'; "
    "base-uri 'self'; form-action 'self'; frame-ancestors 'none'"
)
DOCS_CDN = "https://cdn.jsdelivr.net"
DOCS_PATHS = frozenset({"/docs", "/redoc"})
HEADERS = [
    (b"x-content-type-options", b"nosniff"),
    (b"x-frame-options", b"DENY"),
    (b"referrer-policy", b"same-origin"),
    (b"cross-origin-opener-policy", b"same-origin"),
    (b"permissions-policy", b"camera=(), microphone=(), geolocation=(), payment=()"),
]
_INLINE_SCRIPT = re.compile(rb"<script(?![^>]*\bsrc=)[^>]*>(.*?)</script>", re.S | re.I)


def docs_csp(body: bytes) -> str:
    hashes = " ".join(
        "'sha256-" + base64.b64encode(hashlib.sha256(script).digest()).decode() + "'"
        for script in _INLINE_SCRIPT.findall(body)
    )
    return (
        f"default-src 'self'; script-src 'self' {DOCS_CDN} {hashes}; "
        f"style-src 'self' 'unsafe-inline' {DOCS_CDN}; img-src 'self' data: https:; "
        "worker-src 'self' blob:; connect-src 'self'; object-src 'none'; base-uri 'self'; "
        "frame-ancestors 'none'"
    )


class SecurityHeaders:
    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        https = scope.get("scheme") == "https"
        if scope.get("path") in DOCS_PATHS:
            await self._docs(scope, receive, send, https)
            return

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                message["headers"] = _merge(message.get("headers", []), CSP, https)
            await send(message)

        await self.app(scope, receive, send_with_headers)

    async def _docs(self, scope: Scope, receive: Receive, send: Send, https: bool) -> None:
        # The docs page is small and generated: buffer it to hash its inline script.
        start: Message | None = None
        chunks: list[bytes] = []

        async def buffer(message: Message) -> None:
            nonlocal start
            if message["type"] == "http.response.start":
                start = message
                return
            if message["type"] == "http.response.body":
                chunks.append(message.get("body", b""))
                if message.get("more_body"):
                    return
                body = b"".join(chunks)
                assert start is not None
                start["headers"] = _merge(start.get("headers", []), docs_csp(body), https)
                await send(start)
                await send({"type": "http.response.body", "body": body})
                return
            await send(message)

        await self.app(scope, receive, buffer)


def _merge(headers: list[tuple[bytes, bytes]], csp: str, https: bool) -> list[tuple[bytes, bytes]]:
    ours = [*HEADERS, (b"content-security-policy", csp.encode())]
    if https:
        ours.append((b"strict-transport-security", b"max-age=31536000; includeSubDomains"))
    names = {name for name, _ in ours}
    # A route that set its own value of one of these (none do today) is overridden: one policy.
    return [(k, v) for k, v in headers if k.lower() not in names] + ours
