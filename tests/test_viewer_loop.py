"""One thread changes the viewer: viser's event loop (see app/viewer/loop.py).

viser 1.1.1's ``AsyncMessageBuffer.push`` sets an ``asyncio.Event`` directly from the pushing
thread; with tabs connected, a push from any thread but the loop races the loop's own changes to
that event's waiters ("deque mutated during iteration"). The race itself is too rare to provoke
on demand, so this test holds the invariant that rules it out: with a tab connected and every
kind of update happening (render frames of a running lab, an engine refusal, the collision test,
a library save, a taught path, a ticked checkbox), every message is pushed from the loop.
"""

from __future__ import annotations

import asyncio
import collections
import threading

import numpy as np
import pytest
from support import ViserTab, fast
from viser.infra._async_message_buffer import AsyncMessageBuffer

from app.engine.engine import Engine
from app.viewer.viewer import Viewer


async def _thread_id() -> int:
    return threading.get_ident()


@pytest.mark.slow
def test_every_viewer_update_is_pushed_from_viser_event_loop(tmp_path, monkeypatch):
    """Frames, notifications from the engine thread, results of blocking work: all pushed on the loop."""
    settings = fast(viewer=True, library=tmp_path / "lib")
    engine = Engine(settings)
    engine.start()
    viewer = Viewer(engine, settings)
    viewer.start()
    loop_thread = asyncio.run_coroutine_threadsafe(_thread_id(), viewer.server.get_event_loop()).result(10)
    pushers: collections.Counter[str] = collections.Counter()
    push = AsyncMessageBuffer.push

    def recording_push(self, message):
        here = threading.current_thread()
        pushers["viser loop" if here.ident == loop_thread else here.name] += 1
        return push(self, message)

    monkeypatch.setattr(AsyncMessageBuffer, "push", recording_push)
    tab = ViserTab(viewer.port)
    try:
        tab.wait(lambda: len(viewer.server.get_clients()) == 1)
        tab.click("Step")  # the render loop draws its execution
        tab.set("GuiVector2Message", "Wall point [m]", (1e9, 1.0))  # the engine refuses it: "Not applied"
        tab.click("Run collision test")  # a second of work, then the result in the panel
        tab.click("Save active CMP")  # file I/O, then the status line
        tab.set("GuiCheckboxMessage", "Record demonstration", True)  # shows the teach handle
        t = np.linspace(0, 1.5, 80)
        viewer.learn_path(np.column_stack([t, 1.0 + 0.4 * t, 1.5 + 0.2 * np.sin(t)]))  # from this thread
        tab.wait(lambda: engine.snapshot().iteration >= 1)
        tab.wait(lambda: any(n.startswith("Not applied") for n in tab.notifications()))
        tab.wait(lambda: viewer.panels.collision.last is not None, timeout=60)
        tab.wait(lambda: "Saved" in viewer.library.status.content)
        tab.wait(lambda: viewer.scene.teach.visible and "fit error" in viewer.panels.teach_info.content)
        frames = viewer.frames
        tab.wait(lambda: viewer.frames > frames + 5)
    finally:
        tab.close()
        monkeypatch.undo()
        viewer.stop()
        engine.stop()
    assert pushers["viser loop"] > 0 and set(pushers) == {"viser loop"}, dict(pushers)


def test_a_contact_between_two_frames_is_shown_by_the_next():
    """A frame draws one playback step in several: an impact of 2 steps between two frames is the
    force the next frame shows, also across the loop's end; with nothing passed, the step itself."""
    from app.viewer.scene import _strongest_since

    force = np.zeros((200, 2))
    force[51:53] = [[-300.0, 0.0], [-120.0, 5.0]]
    assert _strongest_since(force, 48, 55) == 51
    assert _strongest_since(force, 53, 57) == 57  # passed no contact: the step itself (no force)
    force[1] = [-40.0, 0.0]
    assert _strongest_since(force, 197, 2) == 1  # across the loop's end
    assert _strongest_since(force, None, 52) == 52
