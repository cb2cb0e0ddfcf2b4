"""Clickjacking in real headless Chromium: a page of another origin that frames the lab's page ``/``
and the viewer gets blank frames (the browser blocks both for the lab's ``frame-ancestors``), while
a page of that origin that allows framing shows; the lab's own ``/`` still shows the viewer inside.

The other origin is a page on another port of 127.0.0.1 (a dev server the user runs, say), served
by a thread of this process; ``http://localhost:<that port>`` is a third origin, the control.
"""

from __future__ import annotations

import pytest
from support import browser_lab, html_site, poll, wait_connected

TIMEOUT_MS = 30_000
pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def lab():
    with browser_lab(1) as lab:
        yield lab


def foreign_page(lab: dict, control: str) -> bytes:
    """The hostile page: the lab's page and the viewer in frames, and a page that may be framed."""
    return (
        "<!doctype html><title>another site</title><p>another site</p>"
        f'<iframe id="lab" src="{lab["api"]}/"></iframe>'
        f'<iframe id="viewer" src="{lab["viewer"]}"></iframe>'
        f'<iframe id="control" src="{control}"></iframe>'
    ).encode()


@pytest.fixture
def other_site(lab):
    """http://127.0.0.1:<free port>/ frames the lab; /plain, a page with no framing policy."""

    def page_for(path: str, port: int) -> bytes:
        if path == "/plain":
            return b"<!doctype html><p>framed fine</p>"
        return foreign_page(lab, f"http://localhost:{port}/plain")

    with html_site(page_for) as url:
        yield url


def frame_text(page, element_id: str) -> str | None:
    """The text of the document in the frame <iframe id=element_id>, or None before it has one."""
    frame = page.query_selector(f"#{element_id}").content_frame()
    if frame is None:
        return None
    try:
        return frame.evaluate("() => document.body ? document.body.innerText : ''")
    except Exception:  # noqa: BLE001 - the frame is navigating
        return None


def test_another_site_cannot_frame_the_lab_or_the_viewer(browser, lab, other_site):
    """Both frames of the lab are blocked (the console names frame-ancestors), none shows the lab;
    the same page's control frame, of a third origin without a policy, shows its text."""
    pg = browser.new_page(viewport={"width": 800, "height": 450})
    blocked: list[str] = []
    pg.on("console", lambda m: blocked.append(m.text) if "frame-ancestors" in m.text else None)
    try:
        pg.goto(other_site)
        poll(lambda: "framed fine" in (frame_text(pg, "control") or ""), 20)
        poll(lambda: len(blocked) >= 2, 20, explain=lambda: blocked)
        assert any(f"Framing '{lab['api']}/'" in m for m in blocked), blocked
        assert any(f"Framing '{lab['viewer']}'" in m for m in blocked), blocked
        for element_id in ("lab", "viewer"):
            text = frame_text(pg, element_id) or ""
            assert "CMP Lab" not in text and "Start" not in text and "framed fine" not in text, text
    finally:
        pg.close()
    assert lab["app"].state.engine.snapshot().status == "idle"


def test_the_labs_own_page_still_shows_the_viewer_inside(browser, lab):
    """GET / of the lab: the viewer in its frame connects and shows its Start button; nothing blocked."""
    pg = browser.new_page(viewport={"width": 900, "height": 560})
    blocked: list[str] = []
    pg.on("console", lambda m: blocked.append(m.text) if "frame-ancestors" in m.text else None)
    try:
        pg.goto(lab["api"] + "/")
        frame = pg.frame_locator("#viewer")
        frame.get_by_role("button", name="Start").wait_for(timeout=TIMEOUT_MS)
        viewer = pg.query_selector("#viewer").content_frame()
        assert viewer is not None and viewer.url == lab["viewer"]
        wait_connected(viewer, TIMEOUT_MS)
        assert blocked == []
    finally:
        pg.close()
