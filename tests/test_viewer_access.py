"""The viewer's controls behind the token: a tab that has not unlocked the lab changes nothing,
a wrong token keeps it locked, the right one unlocks that tab only and until it disconnects; on
loopback (no token) every tab acts at once. Tabs are viser's websocket protocol spoken from
Python (tests/support.py), so the server sees real clients with their own ids."""

from __future__ import annotations

import numpy as np
import pytest
from support import ViserTab, fast

from app.engine import commands as c
from app.engine.engine import Engine
from app.viewer.viewer import Viewer

TOKEN = "s3cret-token"
SLIDER, TEXT = "GuiSliderMessage", "GuiTextMessage"


def make_lab(tmp_path, token: str | None):
    settings = fast(viewer=True, library=tmp_path / "lib")
    engine = Engine(settings)
    engine.start()
    viewer = Viewer(engine, settings, token)
    viewer.start()
    return engine, viewer


@pytest.fixture
def locked_lab(tmp_path):
    engine, viewer = make_lab(tmp_path, TOKEN)
    tabs: list[ViserTab] = []
    yield engine, viewer, tabs
    for tab in tabs:
        tab.close()
    viewer.stop()
    engine.stop()


def open_tab(viewer, tabs) -> ViserTab:
    """A new tab, once the server has counted it as a client and shown it its Access folder."""
    tab = ViserTab(viewer.port)
    tabs.append(tab)
    tab.wait(lambda: tab.find(TEXT, "Token") and tab.find("GuiButtonMessage", "Unlock"))
    return tab


def settled(engine) -> None:
    """Every command queued so far has been applied (commands run in order; this one only reads)."""
    engine.call(c.ExportCMP(None))


def unlock(tab: ViserTab, token: str) -> None:
    tab.set(TEXT, "Token", token)
    tab.click("Unlock")


def test_a_locked_tab_changes_nothing_and_is_told_how_to_unlock(locked_lab, tmp_path):
    """Slider, buttons, a dragged target, teach, library save and collision test from a locked tab:
    the engine is unchanged, no file is written, the tab is told to unlock, the slider and target snap back."""
    engine, viewer, tabs = locked_lab
    tab = open_tab(viewer, tabs)
    before = engine.snapshot()
    target = np.asarray(before.targets[0], float)
    tab.set(SLIDER, "Kp [N/m]", 300.0)
    for label in ("Start", "Step", "Bump inertia ×5", "Reset all", "Save active CMP", "Run collision test"):
        tab.click(label)
    tab.drag("/targets/t0", [(target[0] + 0.2 * i, target[1] - 0.1 * i, 0.0) for i in (1, 2, 3)])
    tab.set("GuiCheckboxMessage", "Record demonstration", True)
    tab.wait(lambda: viewer.access.refusals >= 1 + 6 + 3 + 1)  # slider, 6 buttons, drag start/update/end, record
    settled(engine)
    after = engine.snapshot()
    assert after.status == "idle" and after.iteration == 0 and after.demonstration is None
    assert after.gains == before.gains and after.robot == before.robot and after.targets == before.targets
    assert not (tmp_path / "lib").exists() or not list((tmp_path / "lib").iterdir())
    assert viewer.database.library() == []
    assert viewer.panels.collision.last is None
    tab.wait(lambda: any("Locked" in n and "Unlock" in n for n in tab.notifications()))
    # The shared widgets it moved go back to the lab's values, for the server and in the tab.
    kp = viewer.panels.gains["kp"]
    tab.wait(lambda: kp.value == before.gains.kp and not viewer.panels.record.value)
    tab.wait(lambda: np.allclose(viewer.scene.targets[0].position[:2], target))
    uuid = tab.find(SLIDER, "Kp [N/m]")

    def kp_shown_in_tab():
        updates = [m for m in list(tab.messages) if m["type"] == "GuiUpdateMessage" and m["uuid"] == uuid]
        return updates and updates[-1]["updates"].get("value") == before.gains.kp

    tab.wait(kp_shown_in_tab)


def test_a_wrong_token_keeps_the_tab_locked(locked_lab):
    """Unlock with a wrong token: the tab is told so, and its slider change is still refused."""
    engine, viewer, tabs = locked_lab
    tab = open_tab(viewer, tabs)
    kp = engine.snapshot().gains.kp
    unlock(tab, "wrong-token")
    tab.wait(lambda: any(n.startswith("Wrong token") for n in tab.notifications()))
    assert viewer.access.unlocked == set()
    tab.set(SLIDER, "Kp [N/m]", 300.0)
    tab.wait(lambda: viewer.access.refusals >= 1)
    settled(engine)
    assert engine.snapshot().gains.kp == kp


def test_the_right_token_unlocks_that_tab_only(locked_lab):
    """With the right token a tab's slider, button and drag apply; another tab stays locked."""
    engine, viewer, tabs = locked_lab
    a, b = open_tab(viewer, tabs), open_tab(viewer, tabs)
    unlock(a, TOKEN)
    a.wait(lambda: len(viewer.access.unlocked) == 1)
    a.wait(lambda: any("Unlocked" in str(m.get("updates")) for m in list(a.messages)))
    a.set(SLIDER, "Kp [N/m]", 300.0)
    a.wait(lambda: engine.snapshot().gains.kp == 300.0)
    x, y = engine.snapshot().targets[1]
    a.drag("/targets/t1", [(x + 0.05, y + 0.05, 0.0), (x + 0.1, y + 0.1, 0.0)])
    a.wait(lambda: np.allclose(engine.snapshot().targets[1], (x + 0.1, y + 0.1)))
    a.click("Step")
    a.wait(lambda: engine.snapshot().iteration == 1)
    b.set(SLIDER, "Kd [N s/m]", 77.0)
    b.wait(lambda: viewer.access.refusals >= 1)
    settled(engine)
    assert engine.snapshot().gains.kd != 77.0


def test_a_tab_that_disconnects_is_forgotten(locked_lab):
    """An unlocked tab that closes leaves the unlocked set; the next tab (a new client) starts locked."""
    engine, viewer, tabs = locked_lab
    first = open_tab(viewer, tabs)
    unlock(first, TOKEN)
    first.wait(lambda: len(viewer.access.unlocked) == 1)
    first.close()
    first.wait(lambda: not viewer.server.get_clients() and not viewer.access.unlocked)
    second = open_tab(viewer, tabs)
    second.set(SLIDER, "Kp [N/m]", 300.0)
    second.wait(lambda: viewer.access.refusals >= 1)
    settled(engine)
    assert engine.snapshot().gains.kp != 300.0


def test_on_loopback_every_tab_acts_without_unlocking(tmp_path):
    """No token (loopback): no Access folder, and a tab's slider, button and library save apply at once."""
    engine, viewer = make_lab(tmp_path, None)
    tab = ViserTab(viewer.port)
    try:
        tab.wait(lambda: len(viewer.server.get_clients()) == 1)
        assert viewer.access.token is None and tab.find(TEXT, "Token") is None
        tab.set(SLIDER, "Kp [N/m]", 300.0)
        tab.wait(lambda: engine.snapshot().gains.kp == 300.0)
        tab.click("Step")
        tab.wait(lambda: engine.snapshot().iteration == 1)
        tab.click("Save active CMP")
        tab.wait(lambda: [name for name, *_ in viewer.database.library()] == ["my-cmp"])
        assert viewer.access.refusals == 0
    finally:
        tab.close()
        viewer.stop()
        engine.stop()
