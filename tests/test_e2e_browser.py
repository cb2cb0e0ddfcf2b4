"""End to end in real headless Chromium (see ../shared/BROWSER.md): the lab page, the three.js
scene, and GUI actions that reach the engine. (The README's screenshot is made by
``python -m benchmarks.screenshot``; a test run writes no tracked file.)

Skipped when /usr/bin/chromium is missing, except with CI=true, where that is a failure.
"""

from __future__ import annotations

import re
import threading

import httpx
import pytest
from support import SCRIPT, browser_lab, poll, wait_connected

from app.viewer.gui import GAIN_SLIDERS

TIMEOUT_MS = 30_000

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def lab():
    """The whole lab (uvicorn + engine + viser) on free ports, fast pace, 4 targets."""
    with browser_lab(4) as lab:
        yield lab


@pytest.fixture(scope="module")
def page(browser, lab):
    """One viewer page for the module, connected."""
    pg = browser.new_page(viewport={"width": 1000, "height": 640})
    pg.goto(lab["viewer"])
    wait_connected(pg, TIMEOUT_MS)
    yield pg
    pg.close()


def state(lab) -> dict:
    return httpx.get(lab["api"] + "/api/state", timeout=10).json()


def scene_node(page, name: str, attribute: str = "position"):
    """An attribute of a three.js node by viser name, or None while it does not exist yet."""
    return page.evaluate(
        """([name, attr]) => {
            const m = window.__viserMutable;
            const node = m && m.nodeRefFromName && m.nodeRefFromName[name];
            if (!node) return null;
            const v = node[attr];
            return (v && typeof v === 'object' && 'x' in v) ? [v.x, v.y, v.z] : v;
        }""",
        [name, attribute],
    )


def open_folder(page, title: str) -> None:
    """Expand a GUI folder (collapsed by default) by clicking its title."""
    page.get_by_text(title, exact=True).first.click(timeout=TIMEOUT_MS)


def page_status(page) -> tuple[int, float | None]:
    """(iteration, RMS error [mm]) as shown in the status line of the panel."""
    text = page.inner_text("body")
    m = re.search(r"Iteration (\d+)", text)
    e = re.search(r"RMS error ([0-9.]+) mm", text)
    return (int(m.group(1)) if m else -1), (float(e.group(1)) if e else None)


def test_lab_page_embeds_the_viewer(browser, lab):
    """GET / shows the lab: the viewer in an iframe that connects, whose panel has the status line."""
    pg = browser.new_page(viewport={"width": 900, "height": 560})
    try:
        pg.goto(lab["api"] + "/")
        frame = pg.frame_locator("#viewer")
        frame.get_by_role("button", name="Start").wait_for(timeout=TIMEOUT_MS)
        frame.get_by_text(re.compile(r"Iteration \d+")).first.wait_for(timeout=TIMEOUT_MS)
    finally:
        pg.close()


def test_arm_and_targets_are_in_the_three_js_scene(page, lab):
    """The arm's links, its end effector and every target exist as three.js nodes."""
    poll(lambda: scene_node(page, "/arm/link3") is not None)
    for name in ("/arm/link1", "/arm/link2", "/arm/ee", "/paths/desired"):
        assert scene_node(page, name) is not None, name
    for j, (x, y) in enumerate(state(lab)["targets"]):
        pos = poll(lambda j=j: scene_node(page, f"/targets/t{j}"))
        assert pos[0] == pytest.approx(x, abs=1e-3) and pos[1] == pytest.approx(y, abs=1e-3)


def test_start_raises_the_iteration_counter_and_the_error_falls(page, lab):
    """Clicking Start: the page's iteration counter rises and its RMS error falls."""
    page.get_by_role("button", name="Start").click(timeout=TIMEOUT_MS)
    first = poll(lambda: (s := page_status(page))[0] >= 1 and s[1] is not None and s)
    later = poll(lambda: (s := page_status(page))[0] >= first[0] + 8 and s, timeout=60)
    # fast pace may be several iterations in before the page first shows a number, so the start
    # of learning is read from the history; the page shows that history's error of its iteration
    history = httpx.get(f"{lab['api']}/api/history", timeout=10).json()["iterations"]
    start_mm, shown_mm = (history[i]["mean_rms_error_m"] * 1e3 for i in (0, later[0] - 1))
    assert later[1] == pytest.approx(shown_mm, abs=0.006)  # two decimals on the page
    assert later[1] < start_mm / 5
    assert state(lab)["status"] == "learning"


def test_gain_slider_moved_in_the_page_reaches_the_engine(page, lab):
    """Pressing ArrowRight on the Kp slider raises the engine's kp by one step of the slider."""
    kp = state(lab)["gains"]["kp"]
    open_folder(page, "Gains")
    label_for = page.get_by_text("Kp [N/m]", exact=True).first.get_attribute("for")
    slider = page.locator(f'[id="{label_for}"] [role="slider"]')
    slider.focus(timeout=TIMEOUT_MS)
    slider.press("ArrowRight")
    moved = poll(lambda: (k := state(lab)["gains"]["kp"]) != kp and [k])
    assert moved[0] == pytest.approx(kp + GAIN_SLIDERS["kp"][2])


def test_bump_inertia_button_is_visible_in_the_state(page, lab):
    """Clicking 'Bump inertia ×5' multiplies robot.inertia_scale by five."""
    before = state(lab)["robot"]["inertia_scale"]
    open_folder(page, "Robot")
    page.get_by_role("button", name="Bump inertia ×5").click(timeout=TIMEOUT_MS)
    poll(lambda: abs(state(lab)["robot"]["inertia_scale"] - 5 * before) < 1e-9)


def test_dropping_a_wall_shows_the_wall_and_a_contact_force(page, lab):
    """Ticking 'Wall': the engine has a wall, the scene shows it, and a contact force arrow appears."""
    open_folder(page, "Wall")
    # a click, not check(): viser's checkbox is controlled by the server, so its ticked state
    # arrives after a round trip, which Playwright's check() does not wait for
    page.get_by_role("checkbox", name="Wall").first.click(timeout=TIMEOUT_MS)
    poll(lambda: state(lab)["wall"]["enabled"])
    poll(lambda: scene_node(page, "/wall", "visible") is True)
    poll(
        lambda: scene_node(page, "/force", "visible") is True,
        timeout=60,
        every=0.03,
        explain=lambda: f"engine {state(lab)['status']} at iteration {state(lab)['iteration']}: {state(lab)['error']}",
    )
    it = state(lab)["iteration"]
    forces = httpx.get(f"{lab['api']}/api/iterations/{it}", timeout=10).json()["targets"][0]["force"]
    assert max(abs(f[0]) + abs(f[1]) for f in forces) > 0


def test_collision_test_button_shows_impulses_in_the_page(page, lab):
    """'Run collision test' in the Wall panel shows the CMP and high-gain impulses, and numbers
    the target as the API's active_target does (from 0)."""
    button = page.get_by_role("button", name="Run collision test")
    if not button.is_visible():  # the Wall folder is still open after the wall test
        open_folder(page, "Wall")
    button.click(timeout=TIMEOUT_MS)
    poll(lambda: re.search(r"Impulse CMP [0-9.]+ N s vs high gain [0-9.]+ N s", page.inner_text("body")), timeout=60)
    s = state(lab)
    text = page.inner_text("body")
    assert f"Target {s['active_target']} (as the API counts, from 0), TP after iteration" in text


# --- two tabs and a REST client at once -------------------------------------------------------------
def open_tab(browser, lab):
    """A connected viewer tab with its Gains folder open."""
    pg = browser.new_page(viewport={"width": 800, "height": 600})
    pg.goto(lab["viewer"])
    wait_connected(pg, TIMEOUT_MS)
    open_folder(pg, "Gains")
    return pg


def slider(page, label: str):
    label_for = page.get_by_text(label, exact=True).first.get_attribute("for", timeout=TIMEOUT_MS)
    return page.locator(f'[id="{label_for}"] [role="slider"]')


def slider_value(page, label: str) -> float:
    return float(slider(page, label).get_attribute("aria-valuenow", timeout=TIMEOUT_MS))


def test_two_tabs_and_a_rest_client_see_the_same_state(browser, lab):
    """Two tabs and a REST client at once: a gain moved in one tab reaches the engine and the other
    tab, a REST change reaches both tabs, both show the engine's iteration, nothing fails."""
    client = httpx.Client(base_url=lab["api"], timeout=10, headers=SCRIPT)
    failures: list[str] = []
    stop = threading.Event()

    def hammer() -> None:  # a REST script reading and writing while the tabs are used
        while not stop.is_set():
            for r in (client.get("/api/state"), client.get("/api/history?since=0")):
                if r.status_code != 200:
                    failures.append(f"{r.request.url}: {r.status_code}")
            r = client.patch("/api/config", json={"speed": 4.0})
            if r.status_code != 200:
                failures.append(f"PATCH: {r.status_code} {r.text}")

    assert client.post("/api/learning/start").status_code == 200
    a, b = open_tab(browser, lab), open_tab(browser, lab)
    worker = threading.Thread(target=hammer, daemon=True)
    worker.start()
    try:
        # A gain moved in tab A: in the engine, then in tab B's slider.
        kd = client.get("/api/state").json()["gains"]["kd"]
        knob = slider(a, "Kd [N s/m]")
        knob.focus(timeout=TIMEOUT_MS)
        knob.press("ArrowRight")
        new_kd = poll(lambda: (v := client.get("/api/state").json()["gains"]["kd"]) > kd and v)
        poll(lambda: slider_value(b, "Kd [N s/m]") == pytest.approx(new_kd))
        assert slider_value(a, "Kd [N s/m]") == pytest.approx(new_kd)
        # A REST change: in both tabs.
        assert client.patch("/api/config", json={"gains": {"kp": 345.0}}).status_code == 200
        poll(lambda: slider_value(a, "Kp [N/m]") == 345.0 and slider_value(b, "Kp [N/m]") == 345.0)
        # The iteration counter: learning, both tabs follow; paused, both show the engine's number.
        it = client.get("/api/state").json()["iteration"]
        poll(
            lambda: page_status(a)[0] > it and page_status(b)[0] > it,
            timeout=60,
            explain=lambda: f"engine {client.get('/api/state').json()}, tabs {page_status(a)} {page_status(b)}",
        )
        assert client.post("/api/learning/pause").status_code == 200
        final = poll(lambda: (s := client.get("/api/state").json())["status"] == "paused" and s)
        poll(lambda: page_status(a)[0] == page_status(b)[0] == final["iteration"])
    finally:
        stop.set()
        worker.join(30)
        a.close()
        b.close()
    assert not failures, failures[:5]
    state = client.get("/api/state").json()
    assert state["status"] == "paused" and state["error"] is None
    assert client.get("/api/health").json() == {"status": "ok"}
    assert lab["app"].state.viewer.last_error is None
    client.close()
