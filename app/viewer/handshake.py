"""The viewer's Host and Origin check, in the opening handshake of viser's websocket server.

Browsers apply no CORS to websockets (RFC 6455 §10.2 leaves the Origin check to the server), so
without this any web page the user has open could connect to the viewer and press its buttons,
and a DNS-rebound one could also read it. The check refuses, with a 403 and the reason, before
any message:

- every HTTP request (the page, its files, the websocket upgrade) whose ``Host`` is not one of
  the lab's names on its ports (:meth:`app.origins.Sites.host_refusal`);
- every websocket upgrade whose ``Origin`` is present and not the lab's own
  (:meth:`app.origins.Sites.origin_refusal`). The viewer's page, alone or inside the lab's page
  ``/``, connects with the viewer's own origin; scripts send no Origin.

**Where it hooks in.** viser 1.1.1 has no handshake hook. Its server thread, started inside
``viser.ViserServer(...)``, calls ``websockets.asyncio.server.serve(..., process_request=...)``
(``viser/infra/_infra.py``, ``WebsockServer._background_worker``), and ``ViserServer(...)``
returns once that server listens. :func:`guarded_viser_server` replaces that one name, for the
time of the construction and under a lock, by :func:`_serve_guarded`, which puts the check in
front of viser's own ``process_request``; calls of ``serve`` from outside viser pass untouched.
The same wrapper gives every HTTP answer of the viewer (its page, files, 404s, the refusals) the
lab's ``frame-ancestors`` policy, against clickjacking (:meth:`HandshakeGuard.page_headers`).
If a viser upgrade moves the call, the check is never installed and :func:`guarded_viser_server`
raises :class:`ViewerUnguarded`: the lab refuses to run its viewer unchecked, and every test that
starts a viewer fails (``tests/test_site_guard.py`` also holds the call's place in viser's source, and
``tests/test_frames.py`` that the viewer's index comes out of it with the policy).
"""

from __future__ import annotations

import http
import threading
from collections.abc import Callable
from typing import Any

import viser
import websockets.asyncio.server as ws_server

from app.origins import PAGE_HEADERS, Sites

_SERVE = ws_server.serve  # websockets' own, restored after each construction
_patch_lock = threading.Lock()


class ViewerUnguarded(RuntimeError):
    """viser no longer starts its websocket server where :mod:`app.viewer.handshake` hooks in."""


class HandshakeGuard:
    """The check (a ``process_request`` for websockets) and how many requests it refused."""

    def __init__(self, sites: Sites, rest_port: int):
        self.sites, self.rest_port = sites, rest_port
        self.installed = False  # set when viser's server was built with the check in front
        self.refusals = 0

    def refusal(self, headers: Any, viewer_port: int) -> str | None:
        """Why a request with these headers, arriving at ``viewer_port``, is refused, or None."""
        ports = [viewer_port, self.rest_port]
        reason = self.sites.host_refusal(headers.get("Host"), ports)
        if reason is None and (headers.get("Upgrade") or "").lower() == "websocket":
            origin = headers.get("Origin")
            if origin is not None:
                reason = self.sites.origin_refusal(origin, ports)
        return reason

    def page_headers(self, headers: Any, viewer_port: int) -> list[tuple[str, str]]:
        """What every HTTP answer of the viewer carries: only the lab's own pages may frame it (the
        lab's page ``/`` on the REST port does), and :data:`app.origins.PAGE_HEADERS`. No
        ``X-Frame-Options``: it cannot allow a frame from another port, and ``/`` is one."""
        policy = self.sites.frame_ancestors([viewer_port, self.rest_port], headers.get("Host"))
        return [("Content-Security-Policy", policy), *PAGE_HEADERS]

    def wrap(self, inner: Callable | None) -> Callable:
        """``inner`` (viser's ``process_request``, serving the page) behind the check; every HTTP
        answer it gives (page, files, 404, a refusal) with :meth:`page_headers`."""

        def process_request(connection: Any, request: Any) -> Any:
            port = int(connection.local_address[1])
            reason = self.refusal(request.headers, port)
            if reason is not None:
                self.refusals += 1
                response = connection.respond(http.HTTPStatus.FORBIDDEN, reason + "\n")
            else:
                response = inner(connection, request) if inner is not None else None
            if response is not None:  # None: a websocket upgrade goes on (its 101 is no page)
                for name, value in self.page_headers(request.headers, port):
                    if name in response.headers:  # websockets' Headers add a value; ours replaces
                        del response.headers[name]
                    response.headers[name] = value
            return response

        return process_request


def _serve_guarded(guard: HandshakeGuard) -> Callable:
    def serve(handler: Any, *args: Any, process_request: Callable | None = None, **kwargs: Any) -> Any:
        if not getattr(handler, "__module__", "").startswith("viser."):
            return _SERVE(handler, *args, process_request=process_request, **kwargs)
        guard.installed = True
        return _SERVE(handler, *args, process_request=guard.wrap(process_request), **kwargs)

    return serve


def guarded_viser_server(guard: HandshakeGuard, host: str, port: int) -> viser.ViserServer:
    """``viser.ViserServer(host, port)`` whose every handshake passes ``guard`` first (see the module docstring)."""
    with _patch_lock:
        ws_server.serve = _serve_guarded(guard)  # type: ignore[assignment,misc]
        try:
            server = viser.ViserServer(host=host, port=port, verbose=False)
        finally:
            ws_server.serve = _SERVE  # type: ignore[misc]
    if not guard.installed:
        server.stop()
        raise ViewerUnguarded(
            f"viser {viser.__version__} no longer starts its websocket server through "
            "websockets.asyncio.server.serve: the viewer's Origin and Host check is not in place, so the "
            "viewer is not started (see app/viewer/handshake.py)"
        )
    return server
