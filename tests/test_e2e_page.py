"""The page as a user sees it, in real headless Chromium (see ../shared/BROWSER.md): the charts'
axes and event markers, the Start button's state, the header held to one line, a recording
ended by a reset, and target handles big enough to grab.

uPlot draws axes and points on a canvas, so the page is given a recorder (before any script runs)
that keeps, per canvas, the text and the fill colours of its last full draw.

Skipped when /usr/bin/chromium is missing, except with CI=true, where that is a failure.
"""

from __future__ import annotations

import json
import re

import httpx
import pytest
from support import SCRIPT, browser_lab, poll, running_lab, wait_connected

from app.viewer.plots import DECADES, MARKERS

TIMEOUT_MS = 30_000
pytestmark = pytest.mark.browser

RECORDER = """(() => {
  const drawn = new Map();  // canvas -> {texts: [[text, x, y]], fills: colours of drawn points}
  window.__drawn = drawn;
  const P = CanvasRenderingContext2D.prototype;
  const clear = P.clearRect, text = P.fillText, fill = P.fill;
  const of = (c) => { if (!drawn.has(c)) drawn.set(c, {texts: [], fills: new Set()}); return drawn.get(c); };
  P.clearRect = function (x, y, w, h) {
    if (w >= this.canvas.width && h >= this.canvas.height) drawn.set(this.canvas, {texts: [], fills: new Set()});
    return clear.apply(this, arguments);
  };
  P.fillText = function (t, x, y) {
    of(this.canvas).texts.push([String(t), x, y]);
    return text.apply(this, arguments);
  };
  // uPlot draws a series' points as arcs of one Path2D, filled at once: count the drawn ones.
  const arc = Path2D.prototype.arc;
  Path2D.prototype.arc = function (x, y) {
    if (isFinite(x) && isFinite(y)) this.__arcs = (this.__arcs || 0) + 1;
    return arc.apply(this, arguments);
  };
  P.fill = function (path) {
    if (path && path.__arcs) of(this.canvas).fills.add(String(this.fillStyle));
    return fill.apply(this, arguments);
  };
})();"""

CHARTS = """() => Object.fromEntries([...document.querySelectorAll('.uplot')].map(u => {
  const c = u.querySelector('canvas'), d = window.__drawn.get(c) || {texts: [], fills: new Set()};
  return [u.querySelector('.u-title').textContent,
          {texts: d.texts, fills: [...d.fills], legend: u.querySelector('.u-legend')?.innerText || ''}];
}))"""


@pytest.fixture(scope="module")
def lab():
    """The whole lab on free ports, 2 targets, in live pace at 100x: each execution plays once in
    20 ms and the arm then stands still, so the page draws no 3-D frames while a test reads its
    charts (in fast pace the last execution loops, and software WebGL keeps a core busy)."""
    with browser_lab(2, pace="live", speed=100.0) as lab:
        yield lab


@pytest.fixture(scope="module")
def page(browser, lab):
    """One viewer page with the canvas recorder, connected; tall enough to show every chart."""
    pg = browser.new_page(viewport={"width": 1000, "height": 1400})
    pg.add_init_script(RECORDER)
    pg.goto(lab["viewer"])
    wait_connected(pg, TIMEOUT_MS)
    yield pg
    pg.close()


def api(lab, method: str, path: str, body=None) -> dict:
    r = httpx.request(method, lab["api"] + path, json=body, headers=SCRIPT, timeout=60)
    assert r.status_code == 200, r.text
    return r.json()


def charts(page) -> dict[str, dict]:
    return page.evaluate(CHARTS)


def axes(chart: dict) -> tuple[list[str], list[str]]:
    """(x labels, y labels) of a chart: the x axis's share the lowest row of numbers."""
    numbers = [(t, x, y) for t, x, y in chart["texts"] if re.fullmatch(r"-?[0-9.,]+", t)]
    if not numbers:
        return [], []
    bottom = max(y for _, _, y in numbers)
    return [t for t, _, y in numbers if y == bottom], [t for t, _, y in numbers if y != bottom]


def chart(page, start: str) -> dict:
    """The chart whose title begins with ``start`` (nothing drawn while it is not on the page yet)."""
    return next((v for k, v in charts(page).items() if k.startswith(start)), {"texts": [], "fills": [], "legend": ""})


# uPlot's own view of the error chart (viser registers each chart under window.__viserTestpoints):
# its x scale, the x values it holds and how often it was built, for a failure's message.
UPLOT_STATE = """() => Object.values((window.__viserTestpoints || {}).uplots || {}).map(({chart: u, createCount}) => {
  const xs = u.data[0];
  return [u.root.querySelector('.u-title')?.textContent, u.scales.x.min, u.scales.x.max, xs[0], xs[xs.length - 1],
          xs.length, createCount];
}).filter(([title]) => title && title.startsWith('Tracking error'))"""


def error_chart_state(page, lab):
    """What a failed chart poll saw: the drawn axes, uPlot's x scale and data, the lab's iteration
    and the viewer's render loop (frames, last error)."""

    def explain() -> str:
        viewer = lab["app"].state.viewer
        drawn = axes(chart(page, "Tracking error"))
        state = api(lab, "GET", "/api/state")
        return (
            f"drawn axes {drawn}; uPlot (title, x min, x max, first x, last x, points, builds) "
            f"{page.evaluate(UPLOT_STATE)}; lab at iteration {state['iteration']} ({state['status']}); "
            f"viewer frames {viewer.frames}, last error {viewer.last_error!r}"
        )

    return explain


def learn(lab, iterations: int) -> None:
    for _ in range(iterations):
        api(lab, "POST", "/api/learning/step?wait=true")


def test_a_fresh_page_has_framed_empty_charts(page, lab):
    """Before any learning the error chart shows iterations 0-10 and every decade, no stray axes."""
    api(lab, "POST", "/api/learning/reset", {"scope": "tp"})
    framed = (["0", "5", "10"], [f"{d:,g}" for d in DECADES])
    poll(lambda: axes(chart(page, "Tracking error")) == framed, explain=error_chart_state(page, lab))


def test_charts_after_learning_label_their_axes_plainly(page, lab):
    """After three iterations: every decade labelled and none cut at the top, whole iterations only,
    legends that name their series, and every TP chart with two y labels or more (not a lone 0)."""
    learn(lab, 3)
    poll(lambda: axes(chart(page, "Tracking error"))[0] == ["1", "2", "3"], explain=error_chart_state(page, lab))
    error = chart(page, "Tracking error")
    xs, ys = axes(error)
    assert ys == [f"{d:,g}" for d in DECADES]
    top = min(y for t, _, y in error["texts"] if t == "1,000")
    assert top >= 8, f"the top decade's label is drawn at y={top} px, cut by the canvas edge"
    assert "mean RMS [mm]" in error["legend"] and "--" not in error["legend"]
    for label in MARKERS:
        assert label in error["legend"]
    tps = {k: v for k, v in charts(page).items() if k.startswith("TP of joint")}
    assert len(tps) == 3
    for title, c in tps.items():
        assert len(axes(c)[1]) >= 2, f"{title}: y labels {axes(c)[1]}"
    for title, c in charts(page).items():  # uPlot centres a y label on its tick: 6 px is half a line
        ys = [y for t, _, y in c["texts"] if t in axes(c)[1]]
        assert min(ys) >= 6, f"{title}: its top y label is cut at y={min(ys)} px"


def test_an_inertia_bump_is_marked_on_the_error_chart(page, lab):
    """Bump, one iteration: the error chart draws a point in the bump's colour (and none before)."""
    colour = MARKERS["inertia bump"][0]
    assert colour not in chart(page, "Tracking error")["fills"]
    n = api(lab, "GET", "/api/state")["iteration"]
    api(lab, "POST", "/api/robot/bump-inertia", {"factor": 2.0})
    learn(lab, 1)
    poll(
        lambda: axes(chart(page, "Tracking error"))[0][-1:] == [str(n + 1)] or None,
        explain=error_chart_state(page, lab),
    )
    poll(lambda: colour in chart(page, "Tracking error")["fills"], explain=lambda: chart(page, "Tracking error"))
    page.screenshot(path="/tmp/cmp-lab-page-events.png")


def test_a_reset_leaves_none_of_the_old_axes(page, lab):
    """Reset TP after learning: the error chart is back to iterations 0-10, the TP charts to their
    empty frame (0-2 s, -1 to 1), not the iterations and torques shown before."""
    api(lab, "POST", "/api/learning/reset", {"scope": "tp"})
    poll(lambda: axes(chart(page, "Tracking error"))[0] == ["0", "5", "10"], explain=error_chart_state(page, lab))
    for title, c in charts(page).items():
        if title.startswith("TP of joint"):
            poll(
                lambda t=title: (
                    axes(charts(page)[t]) == (["0", "0.5", "1", "1.5", "2"], ["-1", "-0.5", "0", "0.5", "1"])
                )
            )
    page.screenshot(path="/tmp/cmp-lab-page-reset.png")


def test_start_shows_what_learning_does(page, lab):
    """Start reads Running… (disabled) while learning runs, Resume once paused."""
    page.get_by_role("button", name="Start").click(timeout=TIMEOUT_MS)
    running = page.get_by_role("button", name="Running…")
    running.wait_for(timeout=TIMEOUT_MS)
    assert running.is_disabled()
    page.get_by_role("button", name="Pause").click(timeout=TIMEOUT_MS)
    page.get_by_role("button", name="Resume").wait_for(timeout=TIMEOUT_MS)
    assert api(lab, "GET", "/api/state")["status"] == "paused"


def teach_visible(page) -> bool | None:
    """Whether the teach handle is shown; None when the page has no such node (viser unmounts a
    hidden node's object)."""
    return page.evaluate(
        "() => { const m = window.__viserMutable; const n = m && m.nodeRefFromName['/teach'];"
        " return n ? n.visible : null; }"
    )


def test_a_reset_ends_a_recording(page, lab):
    """Record ticked, then Reset TP (at iteration 0 too): Record unticked, its handle hidden."""
    page.get_by_text("Teach", exact=True).first.click(timeout=TIMEOUT_MS)
    record = page.get_by_label("Record demonstration")
    for _ in range(2):  # the second reset comes at iteration 0, where no counter fell
        record.check(timeout=TIMEOUT_MS)
        poll(lambda: teach_visible(page) is True)
        api(lab, "POST", "/api/learning/reset", {"scope": "tp"})
        poll(
            lambda: not record.is_checked() and not teach_visible(page),
            explain=lambda: f"checked {record.is_checked()}, handle visible {teach_visible(page)}",
        )


def test_target_handles_are_big_enough_to_grab(page, lab):
    """A target's drag handle (its arrows are ``scale`` long in the world) spans 45 px or more on
    a 1000 px wide page, seen from the lab's camera (at scale 0.22 it was about 30 px)."""
    scale = lab["app"].state.viewer.scene.targets[0].scale
    size = page.evaluate(
        """(scale) => {
        const m = window.__viserMutable, node = m && m.nodeRefFromName['/targets/t0'];
        if (!node || !m.camera) return null;
        const a = node.getWorldPosition(node.position.clone()), b = a.clone();
        b.x += scale;
        const r = m.canvas.getBoundingClientRect();
        const px = v => {
            const p = v.clone().project(m.camera);
            return [(p.x + 1) / 2 * r.width, (1 - p.y) / 2 * r.height];
        };
        const [ax, ay] = px(a), [bx, by] = px(b);
        return Math.hypot(bx - ax, by - ay);
    }""",
        scale,
    )
    assert size is not None and size >= 45, size


def test_the_header_stays_one_line_whatever_the_message(browser, lab):
    """GET / with a 600-character error: the header keeps its height, cuts the line with an
    ellipsis and carries the whole message in its tooltip."""
    pg = browser.new_page(viewport={"width": 900, "height": 560})
    try:
        state = api(lab, "GET", "/api/state")
        long = "the arm diverged " + "and kept spinning " * 33
        pg.route("**/api/state", lambda route: route.fulfill(json={**state, "status": "error", "error": long}))
        pg.goto(lab["api"] + "/")
        pg.wait_for_function(
            "() => document.getElementById('status').title.includes('kept spinning')", timeout=TIMEOUT_MS
        )
        box = pg.evaluate(
            """() => { const h = document.querySelector('header'), s = document.getElementById('status');
            return {header: h.getBoundingClientRect().height, line: parseFloat(getComputedStyle(h).fontSize),
                    cut: s.scrollWidth > s.clientWidth, ellipsis: getComputedStyle(s).textOverflow,
                    title: s.title}; }"""
        )
        assert box["cut"] and box["ellipsis"] == "ellipsis" and long.strip() in box["title"]
        assert box["header"] < 3 * box["line"], json.dumps(box)  # one line, not three
        pg.screenshot(path="/tmp/cmp-lab-page-header.png")
    finally:
        pg.close()


def test_with_the_viewer_the_status_line_is_the_panels_alone(browser, lab):
    """GET / with the viewer: the panel shows the iteration and the header does not repeat it, so
    the two cannot disagree (the header, refreshed by its own poll, was an iteration behind the
    panel in a fifth of samples at one iteration a second)."""
    pg = browser.new_page(viewport={"width": 900, "height": 560})
    try:
        pg.goto(lab["api"] + "/")
        frame = pg.frame_locator("#viewer")
        n = api(lab, "GET", "/api/state")["iteration"]
        learn(lab, 1)
        frame.get_by_text(f"Iteration {n + 1}").first.wait_for(timeout=TIMEOUT_MS)
        pg.wait_for_function("() => document.getElementById('status').innerText !== 'connecting…'", timeout=TIMEOUT_MS)
        assert "iteration" not in pg.inner_text("header").lower()
    finally:
        pg.close()


def test_without_the_viewer_the_header_shows_the_status_line(browser):
    """GET / of a lab started without the viewer: the header carries the iteration and the status."""
    with running_lab(pace="fast", n_targets=1, viewer=False) as (_, port):
        pg = browser.new_page(viewport={"width": 900, "height": 560})
        try:
            pg.goto(f"http://127.0.0.1:{port}/")
            pg.wait_for_function(
                "() => document.getElementById('status').innerText.includes('iteration 0')", timeout=TIMEOUT_MS
            )
            assert "idle" in pg.inner_text("#status") and "The viewer is off" in pg.inner_text("body")
        finally:
            pg.close()
