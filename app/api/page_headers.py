"""What every REST response tells the browser about itself: who may frame it, and no guessing.

Clickjacking: a web page the user has open could show the lab's page in an invisible frame and
trick clicks into it. Following the OWASP Clickjacking Defense Cheat Sheet, every response (pages,
API routes, errors, the guards' refusals, an unexpected 500) carries

- ``Content-Security-Policy: frame-ancestors ...``: only the lab's own pages (the REST and viewer
  origins, :meth:`app.origins.Sites.frame_ancestors`) may frame it;
- ``X-Frame-Options: SAMEORIGIN`` for browsers without ``frame-ancestors`` (a browser that has it
  ignores this one). Nothing frames the REST pages but themselves; the viewer, framed by the
  lab's page ``/`` from another port, which this header cannot express, sends the CSP alone
  (:mod:`app.viewer.handshake`);
- ``X-Content-Type-Options: nosniff`` and ``Referrer-Policy: no-referrer`` (:data:`app.origins.PAGE_HEADERS`).

``/docs`` and ``/redoc`` may also load images only from the lab (``img-src``): ReDoc's bundle
shows its maker's logo from a CDN, and the docs work offline.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

from app.origins import PAGE_HEADERS, Sites

DOCS = frozenset({"/docs", "/redoc"})
DOCS_IMAGES = "img-src 'self' data: blob:"
UNEXPECTED = "an unexpected error in the lab (the server's log has the details)"


def _header(scope: dict[str, Any], name: bytes) -> str | None:
    for k, v in scope.get("headers", ()):
        if k == name:
            return v.decode("latin-1")
    return None


class PageHeaders:
    """Pure ASGI middleware, the outermost: the headers of the module docstring on every response."""

    def __init__(self, app, sites: Sites, port: int, viewer_port: Callable[[], int | None] = lambda: None):
        self.app, self.sites, self.port, self.viewer_port = app, sites, port, viewer_port

    def headers(self, scope: dict[str, Any]) -> list[tuple[bytes, bytes]]:
        """The headers for this request: its CSP, X-Frame-Options and :data:`app.origins.PAGE_HEADERS`."""
        server = scope.get("server") or (None, None)
        ports = [p for p in (server[1], self.port, self.viewer_port()) if p]
        policy = self.sites.frame_ancestors(ports, _header(scope, b"host"))
        if scope.get("path") in DOCS:
            policy = f"{DOCS_IMAGES}; {policy}"
        own = [("Content-Security-Policy", policy), ("X-Frame-Options", "SAMEORIGIN"), *PAGE_HEADERS]
        return [(k.lower().encode(), v.encode()) for k, v in own]

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        ours = self.headers(scope)
        names = {k for k, _ in ours}
        started = False

        async def with_headers(message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
                kept = [(k, v) for k, v in message.get("headers", ()) if k.lower() not in names]
                message = {**message, "headers": kept + ours}
            await send(message)

        try:
            await self.app(scope, receive, with_headers)
        except Exception:
            # Starlette's own 500 is sent from outside every middleware, without these headers:
            # send it from here; Starlette then only re-raises (to the server's log, or a test).
            if not started:
                body = json.dumps({"message": UNEXPECTED, "detail": UNEXPECTED}).encode()
                plain = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
                await with_headers({"type": "http.response.start", "status": 500, "headers": plain})
                await with_headers({"type": "http.response.body", "body": body})
            raise
