"""What the engine has published: one immutable :class:`Snapshot` and its REST bodies, swapped together.

The engine thread is the only writer; routes, the viewer and the state keeper read. A reader
takes one reference under the lock and then owns an unchanging picture: the snapshot's arrays
are read-only and the bodies are bytes. The JSON is made outside the lock (see
:func:`app.engine.serialize.bodies`), so a reader never waits for serialization.
"""

from __future__ import annotations

import threading
from dataclasses import replace

from app.engine import serialize
from app.engine.snapshot import Snapshot


class Published:
    """The latest snapshot and its bodies; ``swap`` publishes a new pair."""

    def __init__(self, first: Snapshot):
        self._lock = threading.Lock()
        self._snapshot, self._bodies = first, serialize.bodies(first)

    def snapshot(self) -> Snapshot:
        with self._lock:
            return self._snapshot

    def bodies(self) -> serialize.Bodies:
        with self._lock:
            return self._bodies

    @property
    def version(self) -> int:
        return self.snapshot().version

    def swap(self, snap: Snapshot) -> None:
        """Publish ``snap`` (the bodies that did not change are reused)."""
        bodies = serialize.bodies(snap, self._bodies)
        with self._lock:
            self._snapshot, self._bodies = snap, bodies

    def mark_error(self, error: str | None) -> None:
        """The last snapshot's data with ``status: "error"``, for when building a new one is what
        fails; its state body then says only the status, the error and the version."""
        with self._lock:
            version = self._snapshot.version + 1
            state = {"status": "error", "error": error, "version": version}
            self._snapshot = replace(self._snapshot, status="error", error=error, version=version)
            self._bodies = replace(self._bodies, state=serialize.dumps(state))
