"""How the viewer's controls act on the lab: behind the access check, as engine commands, on viser's loop.

Every callback made here is ``async``: viser awaits it on its event loop, in the order the
browser sent its events (plain ``def`` callbacks run on a thread pool, possibly reordered, and
would change widgets from a foreign thread, see :mod:`app.viewer.loop`). A callback first asks
:class:`~app.viewer.access.ViewerAccess` whether the event's tab may act, then only queues a
frozen command for the engine (or awaits blocking work on a worker). Refusals of the engine come
back on the engine thread and are posted to the loop as notifications.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Coroutine
from concurrent.futures import Future
from typing import Any

import viser

from app.engine import commands as c
from app.engine.engine import Engine
from app.engine.errors import EngineStopped
from app.viewer.access import ViewerAccess
from app.viewer.loop import ViewerLoop

Callback = Callable[[Any], Coroutine[Any, Any, None]]


class Actions:
    """The one way a viewer control changes the lab."""

    def __init__(self, server: viser.ViserServer, engine: Engine, access: ViewerAccess, loop: ViewerLoop):
        self.server, self.engine, self.access, self.loop = server, engine, access, loop

    def allows(self, event: Any) -> bool:
        return self.access.allows(event)

    # --- talking to the engine and to every tab -------------------------------------------------
    def notify(self, title: str, body: str) -> None:
        """A short message in every connected tab (from any thread)."""
        self.loop.post(self._notify, title, body)

    def _notify(self, title: str, body: str) -> None:
        for client in list(self.server.get_clients().values()):
            try:
                client.add_notification(title, body, auto_close_seconds=6.0, color="red")
            except Exception:  # noqa: BLE001 - a closing tab must not break the caller
                pass

    def send(self, command: c.Command) -> Future | None:
        """Queue a command; a refusal of the engine pops up as "Not applied" with the reason."""
        try:
            reply = self.engine.submit(command)
        except EngineStopped as exc:
            self.notify("Engine stopped", str(exc))
            return None
        reply.add_done_callback(self._report)
        return reply

    def _report(self, reply: Future) -> None:  # on the engine thread
        exc = reply.exception()
        if exc is not None:
            self.notify("Not applied", str(exc))

    # --- callbacks ------------------------------------------------------------------------------
    def on_click(self, act: Callable[[], Any]) -> Callback:
        """A button's callback: ``act()`` for a tab that may act (a coroutine it returns is awaited)."""

        async def callback(event: viser.GuiEvent) -> None:
            if self.allows(event):
                out = act()
                if inspect.isawaitable(out):
                    await out

        return callback

    def sends(self, make: Callable[[], c.Command]) -> Callback:
        """A button that sends ``make()`` to the engine."""
        return self.on_click(lambda: self.send(make()))

    def on_change(self, make: Callable[[Any], c.Command]) -> Callback:
        """An engine-bound input's on_update: sends ``make(value)`` for a change made in an allowed tab.

        Values the viewer writes itself (``event.client is None``) send nothing. A locked tab's
        change is refused; the viewer writes the engine's value back at its next frame.
        """

        async def callback(event: viser.GuiEvent) -> None:
            if event.client is not None and self.allows(event):
                self.send(make(event.target.value))

        return callback

    def on_local(self, handle: viser.GuiInputHandle[Any], act: Callable[[viser.GuiEvent], Any]) -> Callback:
        """A viewer-side input's on_update (no engine state behind it): ``act(event)`` for every
        accepted change, the viewer's own included; a locked tab's change is put back at once."""
        accepted = [handle.value]

        async def callback(event: viser.GuiEvent) -> None:
            if not self.allows(event):
                # viser 1.1.1 defines value's setter apart from its getter, so mypy sees it read-only.
                handle.value = accepted[0]  # type: ignore[misc]
                return
            accepted[0] = handle.value
            act(event)

        return callback
