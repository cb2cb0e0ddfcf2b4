"""Generalisation end to end in real headless Chromium (see ../shared/BROWSER.md): after learning,
*Fill database* and *Generalise* in the page, a target dragged between two of the paper's targets
is within 5 mm on its first execution, and its TP charts show the prediction's band.

Skipped when /usr/bin/chromium is missing, except with CI=true, where that is a failure.
"""

from __future__ import annotations

import math

import httpx
import numpy as np
import pytest
from support import SCRIPT, browser_lab, poll, wait_connected
from test_database_api import ITERATIONS, MID
from test_e2e_browser import TIMEOUT_MS

pytestmark = pytest.mark.browser
SHOT = "/tmp/cmp-lab-generalise.png"  # a look at the page, outside the repository


@pytest.fixture(scope="module")
def lab():
    """The whole lab on free ports, fast pace, the paper's 8 targets, a database of its own."""
    with browser_lab(8) as lab:
        yield lab


def test_a_target_dragged_with_generalise_on_is_within_5_mm_at_its_first_execution(browser, lab):
    """Learn 12 iterations, press Fill database and tick Generalise in the page, drag target 0 to
    halfway between the paper's targets 0 and 1: its first execution there tracks within 5 mm (from
    zero TPs it is 273 mm), and the active target's TP charts draw the predicted band."""
    api = httpx.Client(base_url=lab["api"], timeout=30, headers=SCRIPT)
    page = browser.new_page(viewport={"width": 1000, "height": 900})
    try:
        for _ in range(ITERATIONS):
            assert api.post("/api/learning/step").status_code == 200
        page.goto(lab["viewer"])
        wait_connected(page, TIMEOUT_MS)
        page.get_by_role("button", name="Fill database").click(timeout=TIMEOUT_MS)
        poll(lambda: api.get("/api/database").json()["count"] == 8, timeout=20)
        poll(lambda: "Stored 8 CMPs" in page.inner_text("body"), timeout=20)
        page.get_by_role("checkbox", name="Generalise").first.click(timeout=TIMEOUT_MS)
        poll(lambda: api.get("/api/state").json()["generalise"] is True, timeout=20)
        page.wait_for_function(
            "() => !!(window.__viserMutable && window.__viserMutable.nodeRefFromName['/targets/t0'])"
        )
        x0, y0 = api.get("/api/state").json()["targets"][0]
        page.evaluate(
            """([name, a, b]) => {
                const send = window.__viserMutable.sendMessage;
                send({type: 'TransformControlsDragStartMessage', name, owner: ''});
                for (let i = 1; i <= 4; i++) {
                    const p = [a[0] + (b[0] - a[0]) * i / 4, a[1] + (b[1] - a[1]) * i / 4, 0];
                    send({type: 'TransformControlsUpdateMessage', name, owner: '', wxyz: [1, 0, 0, 0], position: p});
                }
                send({type: 'TransformControlsDragEndMessage', name, owner: ''});
            }""",
            ["/targets/t0", [x0, y0], MID],
        )
        state = poll(lambda: (s := api.get("/api/state").json())["generalised"][0] is not None and s, timeout=20)
        assert state["targets"][0] == pytest.approx(MID, abs=1e-6) and state["iteration"] == ITERATIONS
        assert state["active_target"] == 0 and state["generalised"][0]["rows"] == 8
        it = api.post("/api/learning/step").json()["iteration"]
        first = api.get(f"/api/iterations/{it}").json()["targets"][0]["rms_error_m"]
        print(f"\nbrowser: target 0 dragged to {np.round(MID, 3).tolist()}, first execution {first * 1e3:.2f} mm")
        assert first < 5e-3
        poll(lambda: "starts from the CMP predicted" in page.inner_text("body"), timeout=20)
        band = poll(lambda: band_drawn(lab), timeout=20)
        assert band > 0
        poll(lambda: scrolled_to(page, "TP of joint 1 [N m], active target"), timeout=20)  # rebuilt with its band
        page.screenshot(path=SHOT)
    finally:
        page.close()
        api.close()
    assert lab["app"].state.viewer.last_error is None


def scrolled_to(page, text: str) -> bool:
    """Scroll the panel to the element with this text; False while it is being rebuilt."""
    from playwright.sync_api import Error

    try:
        page.get_by_text(text).first.scroll_into_view_if_needed(timeout=2000)
    except Error:
        return False
    return True


def band_drawn(lab) -> float:
    """The width [N m] of joint 1's predicted band as the viewer last sent it (0: none)."""
    data = lab["app"].state.viewer.plots.tp[0].data
    if len(data) < 7:
        return 0.0
    width = np.asarray(data[5]) - np.asarray(data[6])
    return float(np.nanmean(width)) if np.isfinite(width).any() and not math.isnan(np.nanmean(width)) else 0.0
