"""Tabs that come and go, in real headless Chromium (see ../shared/BROWSER.md), while the lab learns
in fast pace: ten tabs opened and closed, a page reloaded, a tab closed in the middle of a target
drag. Afterwards no client or thread is left behind, nothing is stuck and nothing failed.

Skipped when /usr/bin/chromium is missing, except with CI=true, where that is a failure.
"""

from __future__ import annotations

import math
import os
import threading

import httpx
import pytest
from support import CHROMIUM, FLAGS, SCRIPT, poll, require_chromium, running_lab

TIMEOUT_MS = 30_000
# Issue 5 asks for ten tabs. Ten software-WebGL tabs at once take 60-80 s to connect on 2 shared
# cores (one GPU process draws them all; the whole file took 118 s at load 10); CMP_LAB_E2E_TABS=3
# is a quicker run of the same checks.
N_TABS = int(os.environ.get("CMP_LAB_E2E_TABS", "10"))
N_RELOADS = 3
THREAD_MARGIN = 3  # worker pools (anyio, viser's callback executor) may keep a few idle threads
# The page is connected and has drawn the arm.
CONNECTED = """() => {
    const m = window.__viserMutable;
    return !!document.body && !document.body.innerText.includes('Connecting...')
        && !!(m && m.nodeRefFromName && m.nodeRefFromName['/arm/link1']);
}"""

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def lab():
    """The whole lab (uvicorn + engine + viser) on free ports, fast pace, 4 targets."""
    require_chromium()
    with running_lab(pace="fast", n_targets=4) as (app, port):
        client = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10, headers=SCRIPT)
        yield {"api": client, "viewer": f"http://127.0.0.1:{app.state.viewer.port}/", "app": app}
        client.close()


@pytest.fixture(scope="module")
def browser(lab):
    """Chromium, warmed up: one tab opened and closed so that the baselines below are steady."""
    require_chromium()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        assert lab["api"].post("/api/learning/start").status_code == 200
        pg = open_page(b, lab)
        pg.close()
        poll(lambda: clients(lab) == 0)
        yield b
        b.close()


def state(lab) -> dict:
    r = lab["api"].get("/api/state")
    assert r.status_code == 200, r.text
    return r.json()


def clients(lab) -> int:
    return len(lab["app"].state.viewer.server.get_clients())


def open_page(browser, lab, width: int = 400, height: int = 300, wait: bool = True):
    pg = browser.new_page(viewport={"width": width, "height": height})
    pg.goto(lab["viewer"], wait_until="commit")
    if wait:
        pg.wait_for_function(CONNECTED, timeout=TIMEOUT_MS)
    return pg


def scene_position(page, name: str):
    """[x, y, z] of a three.js node by viser name, or None while it does not exist yet."""
    return page.evaluate(
        """(name) => {
            const m = window.__viserMutable;
            const node = m && m.nodeRefFromName && m.nodeRefFromName[name];
            return node ? [node.position.x, node.position.y, node.position.z] : null;
        }""",
        name,
    )


def page_shows_targets(page, targets) -> bool:
    for j, (x, y) in enumerate(targets):
        pos = scene_position(page, f"/targets/t{j}")
        if pos is None or abs(pos[0] - x) > 1e-3 or abs(pos[1] - y) > 1e-3:
            return False
    return True


def learn(lab) -> None:
    """Learning from zeroed TPs, so that every test starts from the same state however many fast
    iterations the tests before it ran (without the Q-filter, some 500 made this preset diverge)."""
    assert lab["api"].post("/api/learning/reset", json={"scope": "tp"}).status_code == 200
    assert lab["api"].post("/api/learning/start").status_code == 200


def assert_lab_healthy(lab, baseline_threads: int | None = None) -> None:
    """Health ok, engine thread alive, learning, no error, the iteration still rising, viewer fine."""
    app = lab["app"]
    assert lab["api"].get("/api/health").json() == {"status": "ok"}
    assert app.state.engine.alive
    first = state(lab)
    assert first["status"] == "learning" and first["error"] is None, first
    poll(lambda: state(lab)["iteration"] > first["iteration"])
    assert app.state.viewer.last_error is None
    if baseline_threads is not None:
        poll(lambda: threading.active_count() <= baseline_threads + THREAD_MARGIN)


def test_tabs_open_and_close_without_leaks(browser, lab):
    """N_TABS 400x300 tabs at once, all connected, then all closed: client count back to its baseline,
    thread count within a small margin of it, the engine still learning."""
    learn(lab)
    clients_before, threads_before = clients(lab), threading.active_count()
    pages = [open_page(browser, lab, wait=False) for _ in range(N_TABS)]
    try:
        for pg in pages:
            pg.wait_for_function(CONNECTED, timeout=TIMEOUT_MS * N_TABS // 3)
        poll(lambda: clients(lab) == clients_before + N_TABS)
        threads_open = threading.active_count()
    finally:
        for pg in pages:
            pg.close()
    poll(lambda: clients(lab) == clients_before)
    assert_lab_healthy(lab, threads_before)
    print(
        f"\n{N_TABS} tabs: clients {clients_before} -> {clients_before + N_TABS} -> {clients(lab)}; "
        f"threads {threads_before} -> {threads_open} (open) -> {threading.active_count()}"
    )


def test_reloading_a_page_reconnects_it_and_leaves_one_client(browser, lab):
    """Reloaded three times, the page connects again each time and has the arm; one client stays,
    none once it is closed."""
    learn(lab)
    clients_before, threads_before = clients(lab), threading.active_count()
    pg = open_page(browser, lab)
    try:
        poll(lambda: clients(lab) == clients_before + 1)
        for _ in range(N_RELOADS):
            pg.reload(wait_until="commit")
            pg.wait_for_function(CONNECTED, timeout=TIMEOUT_MS)
            assert scene_position(pg, "/arm/link1") is not None
            poll(lambda: clients(lab) == clients_before + 1)
        poll(lambda: page_shows_targets(pg, state(lab)["targets"]))
    finally:
        pg.close()
    poll(lambda: clients(lab) == clients_before)
    assert_lab_healthy(lab, threads_before)
    print(
        f"\n{N_RELOADS} reloads: clients {clients_before} -> {clients_before + 1} -> {clients(lab)}; "
        f"threads {threads_before} -> {threading.active_count()}"
    )


def gizmo_screen_point(page, name: str, dx: float, dy: float) -> tuple[float, float]:
    """Page pixel of the point (dx, dy, 0) in a gizmo's own frame (its XY plane handle is there)."""
    return tuple(
        page.evaluate(
            """([name, dx, dy]) => {
                const m = window.__viserMutable;
                const node = m.nodeRefFromName[name];
                node.updateWorldMatrix(true, false);
                const p = node.position.clone().set(dx, dy, 0);
                node.localToWorld(p);
                p.project(m.camera);
                const r = m.canvas.getBoundingClientRect();
                return [r.left + (p.x + 1) / 2 * r.width, r.top + (1 - p.y) / 2 * r.height];
            }""",
            [name, dx, dy],
        )
    )


def start_drag(page, lab, j: int, phases: list[str]) -> str:
    """Press the mouse on target j's gizmo and move it a little, without releasing. Returns how the
    drag was made: 'mouse', or 'messages' when the pointer missed the small gizmo in software WebGL
    (then the page sends viser's drag start and transform updates itself, as its gizmo would)."""
    name = f"/targets/t{j}"
    page.wait_for_function(
        "(n) => { const m = window.__viserMutable; return !!(m && m.camera && m.nodeRefFromName[n]); }",
        arg=name,
        timeout=TIMEOUT_MS,
    )
    for _ in range(3):
        x, y = gizmo_screen_point(page, name, 0.06, 0.06)  # the XY plane handle of the gizmo
        page.mouse.move(x, y)
        page.mouse.down()
        for i in range(1, 5):
            page.mouse.move(x + 2 * i, y - 2 * i, steps=2)
        try:
            poll(lambda: "start" in phases and "update" in phases, timeout=3)
            return "mouse"
        except AssertionError:
            page.mouse.up()  # missed: it orbited the camera; release and aim again
            poll(lambda: phases.count("start") == phases.count("end"), timeout=5)
    x0, y0 = state(lab)["targets"][j]
    page.evaluate(
        """([name, x0, y0]) => {
            const send = window.__viserMutable.sendMessage;
            send({type: 'TransformControlsDragStartMessage', name, owner: ''});
            for (let i = 1; i <= 4; i++) {
                send({type: 'TransformControlsUpdateMessage', name, owner: '',
                      wxyz: [1, 0, 0, 0], position: [x0 + 0.01 * i, y0 - 0.01 * i, 0]});
            }
        }""",
        [name, x0, y0],
    )
    poll(lambda: "start" in phases and "update" in phases)
    return "messages"


def test_closing_a_tab_mid_drag_leaves_nothing_stuck(browser, lab):
    """A tab closed while dragging a target: the drag ends on the server, the engine keeps learning,
    the targets stay finite and as many, a new tab shows the API's targets and still follows them."""
    learn(lab)
    clients_before, threads_before = clients(lab), threading.active_count()
    n = len(state(lab)["targets"])
    j = 1
    phases: list[str] = []

    async def record(event) -> None:  # runs next to the viewer's own drag callback
        phases.append(event.phase)

    gizmo = lab["app"].state.viewer.scene.targets[j]
    gizmo.on_update(record)
    pg = open_page(browser, lab, 800, 450)
    try:
        how = start_drag(pg, lab, j, phases)
        assert phases[-1] != "end"
    finally:
        pg.close()  # the mouse button is still down
    poll(lambda: clients(lab) == clients_before)
    poll(lambda: phases[-1] == "end")  # viser ends the drag of a client that left
    # Not stuck: a single step is applied and learning goes on.
    targets = state(lab)["targets"]
    assert len(targets) == n and all(math.isfinite(v) for p in targets for v in p), targets
    assert lab["api"].post("/api/learning/step").status_code == 200
    assert lab["api"].post("/api/learning/start").status_code == 200
    assert_lab_healthy(lab, threads_before)
    # A new tab sees the API's targets, and still follows a change of them (no gizmo left "dragging").
    pg = open_page(browser, lab)
    try:
        poll(lambda: page_shows_targets(pg, state(lab)["targets"]))
        moved = [[x - 0.03, y + 0.02] for x, y in state(lab)["targets"]]
        r = lab["api"].put("/api/targets", json={"targets": moved, "active_target": 0})
        assert r.status_code == 200, r.text
        poll(lambda: page_shows_targets(pg, state(lab)["targets"]))
    finally:
        pg.close()
    poll(lambda: clients(lab) == clients_before)
    assert_lab_healthy(lab, threads_before)
    print(f"\nmid-drag close ({how}): phases {phases}; clients {clients(lab)}; threads {threading.active_count()}")
