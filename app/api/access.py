"""Who may change the lab, from where, and how much they may send: pure ASGI middlewares.

- :class:`BodyLimit`: a request body larger than ``max_bytes`` is a 413 before any route (and so
  the engine) sees it; a declared ``Content-Length`` is checked at once, a chunked body as it
  arrives. The engine thread never waits for a socket: routes hand it finished commands.
- :class:`TokenGuard`: when the lab listens on an address other than loopback, every request that
  is not a read (GET, HEAD, OPTIONS) needs ``Authorization: Bearer <token>`` (or ``X-CMP-Lab-Token``);
  reads stay open. The token comes from ``--token``, else ``CMP_LAB_TOKEN``, else is generated.
- CORS (Starlette's middleware, configured in :func:`cors_origins`) allows only the lab's own
  origins: the REST port and the viewer port on the bound host, ``localhost`` and ``127.0.0.1``.
"""

from __future__ import annotations

import hmac
import json
from collections.abc import Awaitable, Callable
from typing import Any

from app.settings import TOKEN_ENV

Scope = dict[str, Any]
ASGIApp = Callable[[Scope, Callable, Callable], Awaitable[None]]
READS = frozenset({"GET", "HEAD", "OPTIONS"})


def cors_origins(host: str, port: int, viewer_port: int | None) -> list[str]:
    hosts = {host, "localhost", "127.0.0.1"} - {"0.0.0.0", "::"}
    ports = [port] + ([viewer_port] if viewer_port else [])
    return sorted(f"http://{h}:{p}" for h in hosts for p in ports)


async def _reply(send, status: int, message: str, headers: list[tuple[bytes, bytes]] | None = None) -> None:
    body = json.dumps({"message": message, "detail": message}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
            + (headers or []),
        }
    )
    await send({"type": "http.response.body", "body": body})


class BodyLimit:
    """413 for a request body over ``max_bytes`` (declared or streamed)."""

    def __init__(self, app: ASGIApp, max_bytes: int):
        self.app, self.max_bytes = app, max_bytes

    def _too_large(self) -> str:
        return f"request body too large: at most {self.max_bytes} bytes are accepted"

    async def __call__(self, scope: Scope, receive, send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        for k, v in scope.get("headers", ()):
            if k == b"content-length":
                try:
                    declared = int(v)
                except ValueError:
                    return await _reply(send, 400, "invalid Content-Length header")
                if declared > self.max_bytes:
                    return await _reply(send, 413, self._too_large(), [(b"connection", b"close")])
        # Read the whole body here (at most max_bytes of it), then hand it on in one message: the
        # app never sees a partial body, and an oversized chunked one is refused as it arrives.
        chunks, received = [], 0
        while True:
            message = await receive()
            if message["type"] != "http.request":
                return  # the client left before sending its body
            chunk = message.get("body", b"")
            received += len(chunk)
            if received > self.max_bytes:
                return await _reply(send, 413, self._too_large(), [(b"connection", b"close")])
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        replayed = False

        async def replay():
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": b"".join(chunks), "more_body": False}
            return await receive()

        await self.app(scope, replay, send)


class TokenGuard:
    """401 for a write without the right token (see the module docstring); reads pass."""

    def __init__(self, app: ASGIApp, token: str):
        self.app, self.token = app, token.encode()

    def _presented(self, scope: Scope) -> bytes | None:
        for k, v in scope.get("headers", ()):
            if k == b"authorization" and v[:7].lower() == b"bearer ":
                return v[7:].strip()
            if k == b"x-cmp-lab-token":
                return v.strip()
        return None

    async def __call__(self, scope: Scope, receive, send) -> None:
        if scope["type"] != "http" or scope.get("method", "GET") in READS:
            return await self.app(scope, receive, send)
        presented = self._presented(scope)
        if presented is None or not hmac.compare_digest(presented, self.token):
            return await _reply(
                send,
                401,
                "this lab listens beyond localhost: changes need 'Authorization: Bearer <token>' "
                f"(the token printed at start, or ${TOKEN_ENV})",
                [(b"www-authenticate", b"Bearer")],
            )
        await self.app(scope, receive, send)
