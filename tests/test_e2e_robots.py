"""End to end in real headless Chromium: the robot switched from the GUI to the Panda, whose
meshes are drawn; a target dragged in 3-D and relearned; back to the planar arm.

The tests run in order on one lab and one page (software WebGL with the Panda's ~135k mesh
triangles is slow: a few frames per second at 800x450). A screenshot of the Panda is written to
/tmp (never to the repository). Skipped without Chromium or example-robot-data (CI=true: a
missing Chromium fails).
"""

from __future__ import annotations

import io

import httpx
import pytest
from support import browser_lab, poll, wait_connected
from test_e2e_browser import TIMEOUT_MS, scene_node, state

from cmp.robots import available

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not available("panda"), reason="needs example-robot-data (cmp-lab[robots])"),
]
SHOT = "/tmp/cmp-lab-panda.png"


@pytest.fixture(scope="module")
def lab():
    """The whole lab on the planar arm, fast pace, 2 targets."""
    with browser_lab(2) as lab:
        yield lab


@pytest.fixture(scope="module")
def page(browser, lab):
    pg = browser.new_page(viewport={"width": 800, "height": 450})
    pg.goto(lab["viewer"])
    wait_connected(pg, TIMEOUT_MS)
    yield pg
    pg.close()


def node_names(page, prefix: str) -> list[str]:
    """The page's three.js nodes whose viser names start with ``prefix`` (a removed node's React
    ref may leave its name behind, set to null)."""
    return page.evaluate(
        """(prefix) => {
            const m = window.__viserMutable;
            if (!m || !m.nodeRefFromName) return [];
            return Object.entries(m.nodeRefFromName).filter(([n, obj]) => obj && n.startsWith(prefix)).map(([n]) => n);
        }""",
        prefix,
    )


def choose_robot(page, name: str) -> None:
    """Pick ``name`` in the Robot model dropdown, as a user does: open it, click the option."""
    label_for = page.get_by_text("Robot model", exact=True).first.get_attribute("for", timeout=TIMEOUT_MS)
    page.locator(f'[id="{label_for}"]').click(timeout=TIMEOUT_MS)  # a combobox input
    page.get_by_role("option", name=name, exact=True).click(timeout=TIMEOUT_MS)


def dark_share(page) -> float:
    """The share of the WebGL canvas's pixels darker than mid-grey: the arm, not the white
    background nor the light grid."""
    import matplotlib.image

    png = page.locator("canvas").first.screenshot(timeout=TIMEOUT_MS)
    rgb = matplotlib.image.imread(io.BytesIO(png), format="png")[..., :3]
    return float((rgb.mean(axis=2) < 0.5).mean())


def test_the_gui_switches_to_the_panda_and_draws_its_meshes(page, lab):
    """Choosing panda in the GUI switches the engine; the page then has the URDF's mesh nodes and
    no planar links, and its canvas is not blank (screenshot in /tmp)."""
    poll(lambda: scene_node(page, "/arm/link1") is not None, timeout=30)
    choose_robot(page, "panda")
    poll(lambda: state(lab)["robot"]["model"] == "panda", timeout=30)
    meshes = poll(lambda: len(n := node_names(page, "/arm/urdf/visual/")) > 10 and n, timeout=40)
    assert any(n.endswith("/panda_hand") for n in meshes)
    poll(lambda: not node_names(page, "/arm/link"), timeout=20)
    targets = state(lab)["targets"]
    assert all(len(t) == 3 for t in targets)
    pos = poll(lambda: scene_node(page, "/targets/t0"))
    assert pos == pytest.approx(targets[0], abs=1e-3)
    page.screenshot(path=SHOT)
    assert poll(lambda: (share := dark_share(page)) > 0.01 and share, timeout=20)


def test_a_target_dragged_in_3d_is_relearned(page, lab):
    """A target's gizmo dragged up and sideways (viser's drag messages, as the gizmo sends them):
    the engine's target moves in all three coordinates, its path ends there and learning on the
    new path brings its error down."""
    x0, y0, z0 = state(lab)["targets"][1]
    new = [x0, y0 + 0.03, z0 + 0.04]
    page.evaluate(
        """([name, p]) => {
            const send = window.__viserMutable.sendMessage;
            send({type: 'TransformControlsDragStartMessage', name, owner: ''});
            for (let i = 1; i <= 4; i++) {
                const q = [p[0], p[1] - 0.03 * (4 - i) / 4, p[2] - 0.04 * (4 - i) / 4];
                send({type: 'TransformControlsUpdateMessage', name, owner: '', wxyz: [1, 0, 0, 0], position: q});
            }
            send({type: 'TransformControlsDragEndMessage', name, owner: ''});
        }""",
        ["/targets/t1", new],
    )
    moved = poll(lambda: (s := state(lab))["targets"][1] != [x0, y0, z0] and s, timeout=20)
    assert moved["targets"][1] == pytest.approx(new, abs=1e-6)
    api = httpx.Client(base_url=lab["api"], timeout=30, headers={"X-CMP-Lab": "1"})
    try:
        first = api.post("/api/learning/step").json()["iteration"]
        errors = [api.get(f"/api/iterations/{first}").json()["targets"][1]["rms_error_m"]]
        for _ in range(5):
            it = api.post("/api/learning/step").json()["iteration"]
            errors.append(api.get(f"/api/iterations/{it}").json()["targets"][1]["rms_error_m"])
    finally:
        api.close()
    assert errors[-1] < errors[0] / 2, errors


def test_the_gui_switches_back_to_the_planar_arm(page, lab):
    """Choosing planar3 again: the Panda's nodes are removed and the planar links are back."""
    choose_robot(page, "planar3")
    poll(lambda: state(lab)["robot"]["model"] == "planar3", timeout=30)
    poll(lambda: scene_node(page, "/arm/link3") is not None, timeout=30)
    poll(lambda: not node_names(page, "/arm/urdf"), timeout=20)
    assert all(len(t) == 2 for t in state(lab)["targets"])
    assert lab["app"].state.viewer.last_error is None
