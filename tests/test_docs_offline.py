"""/docs and /redoc render in headless Chromium with every request beyond the lab refused (no CDN)."""

from __future__ import annotations

import pytest
from support import CHROMIUM, FLAGS, require_chromium, running_lab

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def lab_and_browser():
    require_chromium()
    from playwright.sync_api import sync_playwright

    with running_lab(viewer=False, pace="fast", n_targets=1) as (_app, port), sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        yield f"http://127.0.0.1:{port}", browser
        browser.close()


def offline_page(browser, base: str):
    """A page whose requests to anywhere but the lab are aborted (and recorded)."""
    page = browser.new_page(viewport={"width": 1000, "height": 700})
    refused: list[str] = []

    def only_the_lab(route):
        if route.request.url.startswith((base, "blob:", "data:")):  # the lab, or the page's own memory
            route.continue_()
        else:
            refused.append(route.request.url)
            route.abort()

    page.route("**/*", only_the_lab)
    return page, refused


def test_swagger_ui_renders_its_operations_without_network(lab_and_browser):
    """/docs shows the lab's operations (GET /api/state among them) with no request leaving the lab."""
    base, browser = lab_and_browser
    page, refused = offline_page(browser, base)
    page.goto(base + "/docs")
    page.wait_for_selector(".opblock", timeout=20_000)
    assert page.locator(".opblock").count() >= 15
    assert "/api/state" in page.inner_text("body")
    assert refused == []
    page.close()


def test_redoc_renders_its_operations_without_network(lab_and_browser):
    """/redoc lists the operations too, offline."""
    base, browser = lab_and_browser
    page, refused = offline_page(browser, base)
    page.goto(base + "/redoc")
    page.wait_for_function("() => document.body.innerText.includes('/api/state')", timeout=20_000)
    assert refused == []
    page.close()
