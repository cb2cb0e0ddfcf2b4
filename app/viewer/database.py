"""The viewer's Database folder: the Generalise switch, *Fill database* and what the database holds.

*Generalise* is engine state (``PATCH /api/config generalise``): ticked, a target added or dragged
gets its CMP predicted from the database at once, and the TP charts show the prediction with its
band. *Fill database* is ``POST /api/database/add-learned``: the engine exports a copy of every
target's CMP and the worker writes them (:mod:`app.store.lab_database`), so that neither the engine
nor viser's loop waits for the disk; the outcome is written into the folder's status line.
"""

from __future__ import annotations

import viser

from app.engine import commands as c
from app.engine.snapshot import Snapshot
from app.store.cmp_database import Row
from app.store.lab_database import LabDatabase
from app.viewer.actions import Actions
from cmp.errors import CMPError


class DatabasePanel:
    """Widgets of the Database folder."""

    def __init__(self, server: viser.ViserServer, actions: Actions, database: LabDatabase):
        gui = server.gui
        self.actions, self.engine, self.database = actions, actions.engine, database
        s = actions.engine.snapshot()
        with gui.add_folder("Database"):
            self.generalise = gui.add_checkbox(
                "Generalise", s.generalise, hint="a target you add or drag gets its CMP predicted from the database"
            )
            self.fill = gui.add_button(
                "Fill database", icon=viser.Icon.DATABASE, hint="store every target's learned CMP with its task"
            )
            text = self._count_text()
            self.status = gui.add_markdown(text[0].upper() + text[1:])
        self.generalise.on_update(actions.on_change(lambda v: c.Configure(generalise=bool(v))))
        self.fill.on_click(actions.on_click(self.do_fill))

    def _count_text(self) -> str:
        n = self.database.read(lambda db: db.count())
        return f"the database holds {n} CMPs, in {self.database.path.name}"

    def follow(self, s: Snapshot) -> None:
        if self.generalise.value != s.generalise:
            self.generalise.value = s.generalise  # type: ignore[misc]  # viser 1.1.1's setter, see gui.py

    # --- Fill database: blocking part on the worker, the outcome on the loop --------------------------
    def _fill(self) -> tuple[list[Row], list[tuple[int, str]], str]:
        rows, skipped = self.database.add_learned(self.engine.call(c.ExportLearned()))
        return rows, skipped, self._count_text()

    async def do_fill(self) -> bool:
        try:
            rows, skipped, count = await self.actions.loop.blocking(self._fill)
        except (CMPError, OSError, RuntimeError, ValueError) as exc:
            self.status.content = f"⚠️ Fill refused: {exc}"
            self.actions.notify("Fill database refused", str(exc))
            return False
        left = "; ".join(f"target {j}: {why}" for j, why in skipped)
        if not rows:
            self.status.content = f"Nothing learned to store yet ({left}); {count}"
            return False
        text = f"Stored {len(rows)} CMPs (rows {rows[0].id}–{rows[-1].id}); {count}"
        self.status.content = text + (f". Left out: {left}" if left else "")
        return True
