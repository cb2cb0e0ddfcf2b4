"""The viewer's Library folder: save the active target's CMP by name, load it back, delete it.

The buttons (for a tab that may change the lab, see :mod:`app.viewer.actions`) run on viser's
event loop and hand the blocking part to the viewer's worker thread: asking the engine for a CMP
copy (or handing it a validated one) and the file I/O, so that neither the engine nor the loop
waits for the disk. Back on the loop every outcome is written into the folder's status line;
refusals (an invalid name, a CMP that does not fit the lab) also pop up as a notification.
"""

from __future__ import annotations

import viser

from app.engine import commands as c
from app.engine.cmp_io import build_cmp
from app.store.library import NAME_RULE, Entry, Library, check_name
from app.viewer.actions import Actions
from cmp.errors import CMPError

NONE = "(none saved)"


class LibraryPanel:
    """Widgets of the Library folder; ``refresh`` rereads the folder's list of names."""

    def __init__(self, server: viser.ViserServer, actions: Actions, library: Library):
        gui = server.gui
        self.actions, self.engine, self.library = actions, actions.engine, library
        with gui.add_folder("Library", expand_by_default=False):
            self.name = gui.add_text("Name", "my-cmp", hint=f"file name in {library.folder}: {NAME_RULE}")
            self.save = gui.add_button("Save active CMP", icon=viser.Icon.DEVICE_FLOPPY)
            self.saved = gui.add_dropdown("Saved", (NONE,), initial_value=NONE)
            self.load = gui.add_button("Load into active target", icon=viser.Icon.UPLOAD)
            self.delete = gui.add_button("Delete", color="red", icon=viser.Icon.TRASH)
            self.status = gui.add_markdown(f"Folder: `{library.folder}`")
        self.name.on_update(actions.on_local(self.name, lambda e: None))
        self.saved.on_update(actions.on_local(self.saved, lambda e: None))
        self.save.on_click(actions.on_click(lambda: self.do_save(self.name.value)))
        self.load.on_click(actions.on_click(lambda: self.do_load(self.saved.value)))
        self.delete.on_click(actions.on_click(lambda: self.do_delete(self.saved.value)))
        self.show_names(self._names())

    def _names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.library.list()) or (NONE,)

    def show_names(self, names: tuple[str, ...], select: str | None = None) -> None:
        self.saved.options = names
        # viser 1.1.1 defines value's setter apart from its getter, so mypy sees it read-only.
        self.saved.value = select if select in names else names[0]  # type: ignore[misc]

    def _refuse(self, what: str, exc: BaseException) -> None:
        self.status.content = f"⚠️ {what} refused: {exc}"
        self.actions.notify(f"{what} refused", str(exc))

    # --- the blocking parts, on the worker ---------------------------------------------------------
    def _save(self, name: str) -> tuple[Entry, tuple[str, ...]]:
        check_name(name)
        entry = self.library.save(name, self.engine.call(c.ExportCMP(None)))
        return entry, self._names()

    def _load(self, name: str) -> None:
        self.engine.call(c.LoadCMP(None, build_cmp(self.library.load(name))))

    def _delete(self, name: str) -> tuple[str, ...]:
        self.library.delete(name)
        return self._names()

    # --- actions, on viser's loop (tests run them with ``viewer.loop.run``) -----------------------
    async def do_save(self, name: str) -> bool:
        try:
            entry, names = await self.actions.loop.blocking(self._save, name)
        except (CMPError, OSError, RuntimeError) as exc:
            self._refuse("Save", exc)
            return False
        self.show_names(names, select=name)
        self.status.content = f"Saved **{entry.name}** ({entry.size_bytes} B)"
        return True

    async def do_load(self, name: str) -> bool:
        if name == NONE:
            self._refuse("Load", ValueError("nothing is saved yet"))
            return False
        try:
            await self.actions.loop.blocking(self._load, name)
        except (CMPError, OSError, RuntimeError, KeyError, TypeError) as exc:
            self._refuse("Load", exc)
            return False
        self.status.content = f"Loaded **{name}** into the active target"
        return True

    async def do_delete(self, name: str) -> bool:
        if name == NONE:
            self._refuse("Delete", ValueError("nothing is saved yet"))
            return False
        try:
            names = await self.actions.loop.blocking(self._delete, name)
        except (CMPError, OSError) as exc:
            self._refuse("Delete", exc)
            return False
        self.show_names(names)
        self.status.content = f"Deleted **{name}**"
        return True
