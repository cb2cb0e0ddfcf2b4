"""End to end in real headless Chromium (see ../shared/BROWSER.md): the lab page, the three.js
scene, and GUI actions that reach the engine. Saves docs/screenshot.png.

Skipped when /usr/bin/chromium is missing, except with CI=true, where that is a failure.
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import threading
import time
from pathlib import Path

import httpx
import pytest

CHROMIUM = os.environ.get("CMP_LAB_CHROMIUM", "/usr/bin/chromium")
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
SCREENSHOT = Path(__file__).resolve().parent.parent / "docs" / "screenshot.png"
TIMEOUT_MS = 30_000


def _require_chromium() -> None:
    if Path(CHROMIUM).exists() or shutil.which(CHROMIUM):
        return
    message = f"{CHROMIUM} not found (apt-get install -y chromium)"
    if os.environ.get("CI") == "true":
        pytest.fail(message)
    pytest.skip(message)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def lab():
    """The whole lab (uvicorn + engine + viser) on free ports, fast pace, 4 targets."""
    _require_chromium()
    import uvicorn

    from app.api import create_app
    from app.settings import Settings

    port = _free_port()
    app = create_app(Settings(port=port, viewer_port=0, pace="fast", n_targets=4))
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started:
        assert time.monotonic() < deadline and thread.is_alive(), "uvicorn did not start"
        time.sleep(0.05)
    base = f"http://127.0.0.1:{port}"
    yield {"api": base, "viewer": f"http://127.0.0.1:{app.state.viewer.port}/"}
    server.should_exit = True
    thread.join(15)


@pytest.fixture(scope="module")
def browser():
    _require_chromium()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def page(browser, lab):
    """One viewer page for the module, connected."""
    pg = browser.new_page(viewport={"width": 1000, "height": 640})
    pg.goto(lab["viewer"])
    pg.wait_for_function("() => !document.body.innerText.includes('Connecting...')", timeout=TIMEOUT_MS)
    yield pg
    pg.close()


def state(lab) -> dict:
    return httpx.get(lab["api"] + "/api/state", timeout=10).json()


def poll(fn, timeout: float = 30.0, every: float = 0.1):
    """fn() until it returns something truthy; fail at the deadline."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = fn()
        if value:
            return value
        time.sleep(every)
    raise AssertionError(f"condition not met within {timeout} s")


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
    """GET / shows the lab: a status line from the API and the viewer in an iframe that connects."""
    pg = browser.new_page(viewport={"width": 900, "height": 560})
    try:
        pg.goto(lab["api"] + "/")
        pg.wait_for_function(
            "() => document.getElementById('status').innerText.includes('iteration')", timeout=TIMEOUT_MS
        )
        frame = pg.frame_locator("#viewer")
        frame.get_by_role("button", name="Start").wait_for(timeout=TIMEOUT_MS)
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
    """Clicking Start: the page's iteration counter rises and its RMS error falls; screenshot saved."""
    page.get_by_role("button", name="Start").click(timeout=TIMEOUT_MS)
    first = poll(lambda: (s := page_status(page))[0] >= 1 and s[1] is not None and s)
    later = poll(lambda: (s := page_status(page))[0] >= first[0] + 8 and s, timeout=60)
    assert later[1] < first[1] / 5
    assert state(lab)["status"] == "learning"
    save_screenshot(page, lab)


def save_screenshot(page, lab) -> None:
    """The lab page (iframe of the viewer) with the learning under way, to docs/screenshot.png."""
    pg = page.context.browser.new_page(viewport={"width": 1280, "height": 720})
    try:
        pg.goto(lab["api"] + "/")
        frame = pg.frame_locator("#viewer")
        frame.get_by_role("button", name="Start").wait_for(timeout=TIMEOUT_MS)
        frame.locator("body").evaluate(
            "() => { const s = document.createElement('style');"
            " s.textContent = '.mantine-Notifications-root { display: none !important; }';"
            " document.head.appendChild(s); }"
        )
        poll(lambda: page_status(page)[0] >= 12, timeout=60)
        time.sleep(1.5)  # let the software renderer draw a few frames of the moving arm
        SCREENSHOT.parent.mkdir(exist_ok=True)
        pg.screenshot(path=str(SCREENSHOT))
    finally:
        pg.close()
    assert SCREENSHOT.stat().st_size > 20_000  # not a blank page


def test_gain_slider_moved_in_the_page_reaches_the_engine(page, lab):
    """Pressing ArrowRight on the Kp slider raises the engine's kp by one step."""
    kp = state(lab)["gains"]["kp"]
    open_folder(page, "Gains")
    label_for = page.get_by_text("Kp [N/m]", exact=True).first.get_attribute("for")
    slider = page.locator(f'[id="{label_for}"] [role="slider"]')
    slider.focus(timeout=TIMEOUT_MS)
    slider.press("ArrowRight")
    poll(lambda: state(lab)["gains"]["kp"] > kp)


def test_bump_inertia_button_is_visible_in_the_state(page, lab):
    """Clicking 'Bump inertia ×5' multiplies robot.inertia_scale by five."""
    before = state(lab)["robot"]["inertia_scale"]
    open_folder(page, "Robot")
    page.get_by_role("button", name="Bump inertia ×5").click(timeout=TIMEOUT_MS)
    poll(lambda: abs(state(lab)["robot"]["inertia_scale"] - 5 * before) < 1e-9)


def test_dropping_a_wall_shows_the_wall_and_a_contact_force(page, lab):
    """Ticking 'Wall': the engine has a wall, the scene shows it, and a contact force arrow appears."""
    open_folder(page, "Wall")
    page.get_by_role("checkbox", name="Wall").first.check(timeout=TIMEOUT_MS)
    poll(lambda: state(lab)["wall"]["enabled"])
    poll(lambda: scene_node(page, "/wall", "visible") is True)
    poll(lambda: scene_node(page, "/force", "visible") is True, timeout=60, every=0.03)
    it = state(lab)["iteration"]
    forces = httpx.get(f"{lab['api']}/api/iterations/{it}", timeout=10).json()["targets"][0]["force"]
    assert max(abs(f[0]) + abs(f[1]) for f in forces) > 0
