"""Who may change the lab from the viewer: the REST token, unlocked once per browser tab.

When the lab listens beyond localhost (see :mod:`app.api.access`) every tab gets its own *Access*
folder at the top of the panel (viser's per-client GUI, seen by that tab only): a *Token* field
and an *Unlock* button. A tab that presented the right token (``hmac.compare_digest``) is
unlocked until it disconnects; a reload is a new client and starts locked. An action from a
locked tab is refused before it reaches the engine: that tab alone is told how to unlock, and
``on_refused`` lets the viewer put the shared widgets it changed back to the engine's values.
On loopback there is no token and every tab may act, as before.

All methods run on viser's event loop (connect and disconnect callbacks are ``async``), so the
set of unlocked clients needs no lock.
"""

from __future__ import annotations

import hmac
import time
from collections.abc import Callable
from typing import Any

import viser

from app.settings import TOKEN_ENV

ORDER = -1.0  # the Access folder comes before every shared widget
NOTICE_INTERVAL = 3.0  # [s], at most one "locked" notification per tab in this time
LOCKED = "**Locked.** This lab listens beyond localhost: enter its token to change it."
UNLOCKED = "**Unlocked**: this tab may change the lab."
HOW_TO_UNLOCK = (
    f"This lab listens beyond localhost. Enter the token printed at its start (or ${TOKEN_ENV}) "
    "in the Access folder at the top of the panel and press Unlock."
)


class _Panel:
    """One tab's Access folder."""

    def __init__(self, gui: viser.GuiApi):
        with gui.add_folder("Access", order=ORDER):
            self.status = gui.add_markdown(LOCKED)
            self.field = gui.add_text("Token", "", hint=f"printed by cmp-lab at start, or ${TOKEN_ENV}")
            self.button = gui.add_button("Unlock", icon=viser.Icon.LOCK_OPEN)


class ViewerAccess:
    """The unlocked clients and the check every viewer action passes (no token: all may act)."""

    def __init__(self, server: viser.ViserServer, token: str | None, on_refused: Callable[[], None] = lambda: None):
        self.token = token
        self.on_refused = on_refused
        self.unlocked: set[int] = set()
        self.refusals = 0  # actions refused so far (for tests and monitoring)
        self._panels: dict[int, _Panel] = {}
        self._noticed: dict[int, float] = {}
        if token is not None:
            server.on_client_connect(self._connected)
            server.on_client_disconnect(self._disconnected)

    async def _connected(self, client: viser.ClientHandle) -> None:
        panel = _Panel(client.gui)
        self._panels[client.client_id] = panel

        async def unlock(_: viser.GuiEvent) -> None:
            self.unlock(client, panel.field.value)

        panel.button.on_click(unlock)

    async def _disconnected(self, client: viser.ClientHandle) -> None:
        self.unlocked.discard(client.client_id)
        self._panels.pop(client.client_id, None)
        self._noticed.pop(client.client_id, None)

    def unlock(self, client: viser.ClientHandle, presented: str) -> bool:
        """Unlock this client if it presents the token; a wrong one is told so and changes nothing."""
        assert self.token is not None
        ok = hmac.compare_digest(presented.strip().encode(), self.token.encode())
        panel = self._panels.get(client.client_id)
        if panel is not None:
            # viser 1.1.1 defines value's setter apart from its getter, so mypy sees it read-only.
            panel.field.value = ""  # type: ignore[misc]
        if not ok:
            client.add_notification("Wrong token", HOW_TO_UNLOCK, auto_close_seconds=8.0, color="red")
            return False
        self.unlocked.add(client.client_id)
        if panel is not None:
            panel.status.content = UNLOCKED
            panel.field.visible = panel.button.visible = False
        return True

    def allows(self, event: Any) -> bool:
        """May this event's client change the lab? A refusal tells that client how to unlock.

        ``event`` is a viser ``GuiEvent`` or ``TransformControlsEvent``. An event without a
        client (a value written by the server itself) is always allowed.
        """
        client_id = getattr(event, "client_id", None)
        if self.token is None or client_id is None or client_id in self.unlocked:
            return True
        self.refusals += 1
        now = time.monotonic()
        client = getattr(event, "client", None)
        if client is not None and now - self._noticed.get(client_id, -NOTICE_INTERVAL) >= NOTICE_INTERVAL:
            self._noticed[client_id] = now
            client.add_notification("Locked: not applied", HOW_TO_UNLOCK, auto_close_seconds=8.0, color="yellow")
        self.on_refused()
        return False
