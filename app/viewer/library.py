"""The viewer's Library folder: save the active target's CMP by name, load it back, delete it.

The library is the named rows of the CMP database (:mod:`app.store.lab_database`).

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
from app.store.lab_database import LabDatabase
from app.store.library import NAME_RULE, check_name
from app.viewer.actions import Actions
from cmp.errors import CMPError

NONE = "(none saved)"


class LibraryPanel:
    """Widgets of the Library folder; ``refresh`` rereads the folder's list of names."""

    def __init__(self, server: viser.ViserServer, actions: Actions, library: LabDatabase):
        gui = server.gui
        self.actions, self.engine, self.library = actions, actions.engine, library
        with gui.add_folder("Library", expand_by_default=False):
            self.name = gui.add_text("Name", "my-cmp", hint=f"saved in {library.path}: {NAME_RULE}")
            self.save = gui.add_button("Save active CMP", icon=viser.Icon.DEVICE_FLOPPY)
            self.saved = gui.add_dropdown("Saved", (NONE,), initial_value=NONE)
            self.load = gui.add_button("Load into active target", icon=viser.Icon.UPLOAD)
            self.delete = gui.add_button("Delete", color="red", icon=viser.Icon.TRASH)
            self.status = gui.add_markdown(f"Database: `{library.path}`")
        self.name.on_update(actions.on_local(self.name, lambda e: None))
        self.saved.on_update(actions.on_local(self.saved, lambda e: None))
        self.save.on_click(actions.on_click(lambda: self.do_save(self.name.value)))
        self.load.on_click(actions.on_click(lambda: self.do_load(self.saved.value)))
        self.delete.on_click(actions.on_click(lambda: self.do_delete(self.saved.value)))
        self.show_names(self._names())

    def _names(self) -> tuple[str, ...]:
        return tuple(name for name, *_ in self.library.library()) or (NONE,)

    def show_names(self, names: tuple[str, ...], select: str | None = None) -> None:
        self.saved.options = names
        # viser 1.1.1 defines value's setter apart from its getter, so mypy sees it read-only.
        self.saved.value = select if select in names else names[0]  # type: ignore[misc]

    def _refuse(self, what: str, exc: BaseException) -> None:
        self.status.content = f"⚠️ {what} refused: {exc}"
        self.actions.notify(f"{what} refused", str(exc))

    # --- the blocking parts, on the worker ---------------------------------------------------------
    def _save(self, name: str) -> tuple[int, tuple[str, ...]]:
        check_name(name)
        cmp_json = self.engine.call(c.ExportCMP(None))
        snap = self.engine.snapshot()
        j = cmp_json["target"]
        target = snap.targets[j] if j < len(snap.targets) else tuple(cmp_json["dmp"]["g"])
        row = self.library.library_put(name, snap.task, cmp_json, target)
        return row.id, self._names()

    def _load(self, name: str) -> None:
        try:
            row = self.library.library_get(name)
        except KeyError:
            raise KeyError(f"no CMP named {name!r} in the library") from None
        self.engine.call(c.LoadCMP(None, build_cmp(row.cmp)))

    def _delete(self, name: str) -> tuple[str, ...]:
        self.library.library_delete(name)
        return self._names()

    # --- actions, on viser's loop (tests run them with ``viewer.loop.run``) -----------------------
    async def do_save(self, name: str) -> bool:
        try:
            row_id, names = await self.actions.loop.blocking(self._save, name)
        except (CMPError, OSError, RuntimeError, ValueError) as exc:
            self._refuse("Save", exc)
            return False
        self.show_names(names, select=name)
        self.status.content = f"Saved **{name}** (database row {row_id})"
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
        except (CMPError, OSError, KeyError) as exc:
            self._refuse("Delete", exc)
            return False
        self.show_names(names)
        self.status.content = f"Deleted **{name}**"
        return True
