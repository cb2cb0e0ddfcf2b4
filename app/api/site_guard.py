"""No web page but the lab's own may drive the REST API: a pure ASGI middleware, outside CORS.

Each request passes three checks, in order; a refusal is a 403 whose ``message`` says why, and
nothing reaches a route (or the engine):

1. ``Host`` must be one of the lab's names on its ports (:meth:`app.origins.Sites.host_refusal`),
   against DNS rebinding. Reads too: a rebound page could read every route.
2. A write (any method but GET, HEAD, OPTIONS) whose ``Origin`` is present must come from the
   lab's own origin (:meth:`app.origins.Sites.origin_refusal`). Browsers send ``Origin`` with
   every cross-site POST (``null`` from sandboxed or privacy-sensitive pages, refused too).
3. A write must carry ``Content-Type: application/json`` or the header ``X-CMP-Lab`` (any value;
   ``1`` by convention). A web page can send neither to another site without a CORS preflight,
   which the lab refuses, so no "simple" request (a form post, a body-less ``POST
   /api/learning/start`` from ``fetch`` or ``sendBeacon``) can act even where check 2 cannot
   see an Origin. Scripts send the header once for their client.

The lab's ports are the one the request arrived at (the ASGI ``server`` of the scope), the
configured REST port and the viewer's port (``viewer_port()``, None while there is no viewer).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

from app.origins import Sites

WRITE_HEADER = "X-CMP-Lab"  # the header that marks a write as sent by a script or the lab's page
READS = frozenset({"GET", "HEAD", "OPTIONS"})
NEEDS_JSON_OR_HEADER = (
    "a change to the lab needs 'Content-Type: application/json' or the header 'X-CMP-Lab: 1' "
    "(no web page can send either to another site unasked, so a form or a body-less request from "
    "another site cannot act); scripts add the header to every request"
)


def _header(scope: dict[str, Any], name: bytes) -> str | None:
    for k, v in scope.get("headers", ()):
        if k == name:
            return v.decode("latin-1")
    return None


def is_json(content_type: str | None) -> bool:
    """``application/json`` (parameters such as ``charset`` allowed), case-insensitive."""
    return content_type is not None and content_type.split(";", 1)[0].strip().lower() == "application/json"


class SiteGuard:
    """403 with a reason for a foreign Host, a write from a foreign Origin, a write that a web page could forge."""

    def __init__(self, app, sites: Sites, port: int, viewer_port: Callable[[], int | None] = lambda: None):
        self.app, self.sites, self.port, self.viewer_port = app, sites, port, viewer_port
        self.refusals = 0  # requests refused so far (for tests and monitoring)

    def ports(self, scope: dict[str, Any]) -> list[int]:
        server = scope.get("server") or (None, None)
        viewer = self.viewer_port()
        return [p for p in (server[1], self.port, viewer) if p]

    def refusal(self, scope: dict[str, Any]) -> str | None:
        """Why this request is refused, or None."""
        ports = self.ports(scope)
        reason = self.sites.host_refusal(_header(scope, b"host"), ports)
        if reason is not None or scope.get("method", "GET") in READS:
            return reason
        origin = _header(scope, b"origin")
        if origin is not None and (reason := self.sites.origin_refusal(origin, ports)) is not None:
            return reason
        if not is_json(_header(scope, b"content-type")) and _header(scope, WRITE_HEADER.lower().encode()) is None:
            return NEEDS_JSON_OR_HEADER
        return None

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http" or (reason := self.refusal(scope)) is None:
            return await self.app(scope, receive, send)
        self.refusals += 1
        body = json.dumps({"message": reason, "detail": reason}).encode()
        headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
        await send({"type": "http.response.start", "status": 403, "headers": headers})
        await send({"type": "http.response.body", "body": body})
