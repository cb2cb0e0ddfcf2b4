"""The viewer's Library folder: save the active target's CMP by name, load it back, delete it.

The buttons' callbacks run on viser's worker threads: they ask the engine for a CMP copy (or hand
it a validated one) through commands and do the file I/O themselves, so the engine never waits
for the disk. Every outcome is written into the folder's status line; refusals (an invalid name,
a CMP that does not fit the lab) also pop up as a notification.
"""

from __future__ import annotations

from collections.abc import Callable

import viser

from app import commands as c
from app.cmp_io import build_cmp
from app.engine import Engine
from app.library import NAME_RULE, Library, check_name
from cmp.errors import CMPError

NONE = "(none saved)"


class LibraryPanel:
    """Widgets of the Library folder; ``refresh`` rereads the folder's list of names."""

    def __init__(self, server: viser.ViserServer, engine: Engine, library: Library, notify: Callable[[str, str], None]):
        gui = server.gui
        self.engine, self.library, self.notify = engine, library, notify
        with gui.add_folder("Library", expand_by_default=False):
            self.name = gui.add_text("Name", "my-cmp", hint=f"file name in {library.folder}: {NAME_RULE}")
            self.save = gui.add_button("Save active CMP", icon=viser.Icon.DEVICE_FLOPPY)
            self.saved = gui.add_dropdown("Saved", (NONE,), initial_value=NONE)
            self.load = gui.add_button("Load into active target", icon=viser.Icon.UPLOAD)
            self.delete = gui.add_button("Delete", color="red", icon=viser.Icon.TRASH)
            self.status = gui.add_markdown(f"Folder: `{library.folder}`")
        self.save.on_click(lambda e: None if self.do_save(self.name.value) else None)
        self.load.on_click(lambda e: None if self.do_load(self.saved.value) else None)
        self.delete.on_click(lambda e: None if self.do_delete(self.saved.value) else None)
        self.refresh()

    def refresh(self, select: str | None = None) -> None:
        names = tuple(e.name for e in self.library.list()) or (NONE,)
        self.saved.options = names
        # viser 1.1.1 defines value's setter apart from its getter, so mypy sees it read-only.
        self.saved.value = select if select in names else names[0]  # type: ignore[misc]

    def _refuse(self, what: str, exc: BaseException) -> None:
        self.status.content = f"⚠️ {what} refused: {exc}"
        self.notify(f"{what} refused", str(exc))

    # --- actions (also called by tests) -----------------------------------------------------------
    def do_save(self, name: str) -> bool:
        try:
            check_name(name)
            entry = self.library.save(name, self.engine.call(c.ExportCMP(None)))
        except (CMPError, OSError, RuntimeError) as exc:
            self._refuse("Save", exc)
            return False
        self.refresh(select=name)
        self.status.content = f"Saved **{entry.name}** ({entry.size_bytes} B)"
        return True

    def do_load(self, name: str) -> bool:
        if name == NONE:
            self._refuse("Load", ValueError("nothing is saved yet"))
            return False
        try:
            self.engine.call(c.LoadCMP(None, build_cmp(self.library.load(name))))
        except (CMPError, OSError, RuntimeError, KeyError, TypeError) as exc:
            self._refuse("Load", exc)
            return False
        self.status.content = f"Loaded **{name}** into the active target"
        return True

    def do_delete(self, name: str) -> bool:
        if name == NONE:
            self._refuse("Delete", ValueError("nothing is saved yet"))
            return False
        try:
            self.library.delete(name)
        except (CMPError, OSError) as exc:
            self._refuse("Delete", exc)
            return False
        self.refresh()
        self.status.content = f"Deleted **{name}**"
        return True
