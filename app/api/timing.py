"""``Server-Timing: app;dur=<ms>`` on every response: how long the lab itself took.

The time runs from the moment the request reached the app to the moment its response headers
left it (a read's whole work; a write's wait for the engine included). A client that measures
more than this waited elsewhere: in its own scheduling, the network or the server's queue.
Browsers' developer tools show the header; ``benchmarks/bench_load.py`` collects it.
"""

from __future__ import annotations

import time

from starlette.types import ASGIApp, Message, Receive, Scope, Send


class ServerTiming:
    """Pure ASGI middleware adding the Server-Timing header (see the module docstring)."""

    def __init__(self, app: ASGIApp):
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        t0 = time.perf_counter()

        async def timed(message: Message) -> None:
            if message["type"] == "http.response.start":
                header = (b"server-timing", b"app;dur=%.2f" % ((time.perf_counter() - t0) * 1e3))
                message = {**message, "headers": [*message.get("headers", ()), header]}
            await send(message)

        await self.app(scope, receive, timed)
