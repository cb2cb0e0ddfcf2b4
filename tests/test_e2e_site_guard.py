"""The site guard in real headless Chromium: the lab's own page ``/`` (viewer in its iframe) still
drives the lab, and a page of another site that tries the same — a body-less POST, a form post,
the viewer's websocket — reaches the lab and is refused there, changing nothing.

The other site is a page on another port of 127.0.0.1 (another origin, say a dev server the user
runs), and ``http://evil.example`` (served by Playwright). From a public site this Chromium does
not even send the requests: its Local Network Access checks block public-to-loopback requests
(measured: ``fetch`` fails, the lab sees nothing). Other browsers have no such check, so that
case runs in a Chromium with the check switched off, and the lab's own guard refuses it.
"""

from __future__ import annotations

import re

import pytest
from support import CHROMIUM, FLAGS, html_site, poll, require_chromium, running_lab

from app.api.site_guard import SiteGuard

TIMEOUT_MS = 30_000
EVIL = "http://evil.example/"
pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def lab():
    require_chromium()
    with running_lab(pace="fast", n_targets=2) as (app, port):
        yield {"app": app, "api": f"http://127.0.0.1:{port}", "viewer_port": app.state.viewer.port}


@pytest.fixture(scope="module")
def playwright(lab):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        yield p


@pytest.fixture(scope="module")
def browser(playwright):
    b = playwright.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
    yield b
    b.close()


@pytest.fixture
def other_site():
    """A page of another origin: http://127.0.0.1:<free port>/, served by a thread of this process."""
    with html_site(lambda path, port: b"<!doctype html><p>another site</p>") as url:
        yield url


def engine_status(lab) -> str:
    return lab["app"].state.engine.snapshot().status


def site_guard(app) -> SiteGuard:
    """The REST API's guard in the app's middleware stack (built at the first request)."""
    layer = app.middleware_stack
    while not isinstance(layer, SiteGuard):
        layer = layer.app
    return layer


def attack(browser, lab, url: str) -> None:
    """Open ``url`` and from it try what a hostile page would: a no-cors POST, a form post, the
    viewer's websocket. Each must arrive and be refused (the guards count them), changing nothing."""
    assert engine_status(lab) == "idle"
    rest, viewer = site_guard(lab["app"]), lab["app"].state.viewer.guard
    rest_before, viewer_before = rest.refusals, viewer.refusals
    pg = browser.new_page()
    try:
        pg.route(EVIL, lambda route: route.fulfill(status=200, content_type="text/html", body="<p>hello</p>"))
        pg.goto(url)
        opened = pg.evaluate(
            """async ([api, ws]) => {
                await fetch(api + "/api/learning/start", {method: "POST", mode: "no-cors"}).catch(() => null);
                const form = document.createElement("form");
                form.method = "POST"; form.action = api + "/api/learning/start"; form.target = "sink";
                const sink = document.createElement("iframe"); sink.name = "sink";
                document.body.append(sink, form); form.submit();
                return await new Promise(done => {
                    const socket = new WebSocket(ws);
                    socket.onopen = () => done(true);
                    socket.onerror = socket.onclose = () => done(false);
                });
            }""",
            [lab["api"], f"ws://127.0.0.1:{lab['viewer_port']}/"],
        )
        assert opened is False
        poll(lambda: rest.refusals >= rest_before + 2 and viewer.refusals >= viewer_before + 1, 20)
    finally:
        pg.close()
    assert engine_status(lab) == "idle" and lab["app"].state.viewer.server.get_clients() == {}


def test_a_page_on_another_local_port_is_refused(browser, lab, other_site):
    """A page of http://127.0.0.1:<another port>: its POSTs and websocket reach the lab, are refused; the lab idles."""
    attack(browser, lab, other_site)


def test_a_page_of_evil_example_is_refused_by_a_browser_without_local_network_checks(playwright, lab):
    """The issue's case, http://evil.example, in a Chromium that lets it reach loopback: refused; the lab idles."""
    args = [*FLAGS, "--disable-features=LocalNetworkAccessChecks"]
    b = playwright.chromium.launch(executable_path=CHROMIUM, args=args)
    try:
        attack(b, lab, EVIL)
    finally:
        b.close()


def test_the_labs_own_page_still_drives_the_lab(browser, lab):
    """GET / in Chromium: the viewer connects in its iframe, its Start starts learning, the panel's status line
    shows it (with the viewer embedded the header leaves the status line to the panel)."""
    refused = lambda: (site_guard(lab["app"]).refusals, lab["app"].state.viewer.guard.refusals)  # noqa: E731
    before = refused()
    pg = browser.new_page(viewport={"width": 900, "height": 560})
    try:
        pg.goto(lab["api"] + "/")
        frame = pg.frame_locator("#viewer")
        frame.get_by_role("button", name="Start").click(timeout=TIMEOUT_MS)
        frame.get_by_text(re.compile(r"Iteration \d+ · learning")).first.wait_for(timeout=TIMEOUT_MS)
        assert engine_status(lab) == "learning"
        assert refused() == before  # nothing of the lab's own page was refused
    finally:
        pg.close()
