"""The bounded history: summaries of every iteration, details of the recent ones, GET /api/history
in pages and downsampled, and snapshots that hold no per-iteration object beyond the window."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from support import fast, lab_client, poll

from app.engine import commands as c
from app.engine import serialize
from app.engine.engine import Engine
from app.engine.history import CHUNK, HistoryLog, HistoryView, buckets, entry_of
from app.engine.snapshot import HistoryEntry, TargetResult
from app.main import create_app


def run(n: int, details: int, spike: int | None = None, diverged: int | None = None) -> HistoryLog:
    """A log of n iterations of two targets (1 mm each), one spike of 900 mm, one divergence."""
    log = HistoryLog(details, serialize.entry_json)
    for i in range(1, n + 1):
        if i == diverged:
            per = (TargetResult(math.nan, math.nan, "joint speed exploded"),)
        else:
            e = 0.9 if i == spike else 1e-3
            per = (TargetResult(e, 2 * e, None), TargetResult(1e-3, 2e-3, None))
        log.append(entry_of(i, per))
    return log


def page(view: HistoryView, **params) -> dict:
    return json.loads(serialize.history_page(view, **params))


def test_every_iteration_keeps_its_summary_and_only_the_window_its_targets():
    """10,000 iterations with a window of 100: all summaries, the last 100 with per-target errors."""
    view = run(10_000, 100).view()
    assert len(view) == 10_000 and view.details_from == 9_901
    assert view[0].targets == () and view[0].mean_rms_error_m == pytest.approx(1e-3)
    assert len(view[9_900].targets) == 2 and view[-1].iteration == 10_000
    assert view[5].std_rms_error_m == 0.0 and view[5].worst_rms_error_m == pytest.approx(1e-3)


def test_a_view_stays_as_it_was_while_the_log_grows_across_chunks():
    """A view of n rows reads the same rows after the log appended more than a chunk."""
    log = run(CHUNK - 1, 10)
    view = log.view()
    before = view.rows(0, view.n).copy()
    for i in range(CHUNK, 2 * CHUNK + 5):
        log.append(entry_of(i, (TargetResult(5.0, 5.0, None),)))
    assert len(view) == CHUNK - 1 and np.array_equal(view.rows(0, view.n), before)
    assert log.view().rows(CHUNK - 2, CHUNK + 1)[:, 0].tolist() == [1e-3, 5.0, 5.0]


def test_pages_say_total_and_next_and_list_targets_only_in_the_window():
    """since/limit page through the run; next is the since of the following page, null at the end;
    entries older than the window have no targets."""
    view = run(2_500, 300).view()
    first = page(view, since=0, limit=1000)
    assert first["total"] == 2_500 and first["next"] == 1000 and first["details_from"] == 2_201
    assert first["details_window"] == 300 and [e["iteration"] for e in first["iterations"]] == list(range(1, 1001))
    seen, since = [], 0
    while since is not None:
        p = page(view, since=since, limit=1000)
        seen += p["iterations"]
        since = p["next"]
    assert [e["iteration"] for e in seen] == list(range(1, 2_501))
    assert all(("targets" in e) == (e["iteration"] >= 2_201) for e in seen)
    assert page(view, since=2_500)["iterations"] == [] and page(view, since=9_999)["next"] is None


def test_downsampled_history_keeps_a_spike_and_a_divergence():
    """max_points=100 over 20,000 iterations: at most 100 buckets covering every iteration once,
    the one 900 mm iteration is its bucket's worst, the diverged one is counted in its bucket."""
    view = run(20_000, 50, spike=12_345, diverged=777).view()
    body = page(view, max_points=100)
    pts = body["iterations"]
    assert len(pts) == 100 and body["bucket"] == 200 and body["next"] is None
    assert pts[0]["first_iteration"] == 1 and pts[-1]["last_iteration"] == 20_000
    assert all(a["last_iteration"] + 1 == b["first_iteration"] for a, b in zip(pts, pts[1:]))
    spike = next(p for p in pts if p["first_iteration"] <= 12_345 <= p["last_iteration"])
    assert spike["worst_rms_error_m"] == pytest.approx(0.9) and spike["max_error_m"] == pytest.approx(1.8)
    assert max(p["max_error_m"] for p in pts) == spike["max_error_m"]
    assert [p["first_iteration"] for p in pts if p["diverged"]] == [601] and sum(
        p["diverged_iterations"] for p in pts
    ) == 1
    assert all(p["mean_rms_error_m"] is not None for p in pts)  # the divergence's NaN does not blank its bucket


def test_buckets_after_since_and_of_a_short_run():
    """Fewer iterations than points: one per bucket; since skips the first iterations."""
    view = run(30, 5).view()
    b = buckets(view, 10, 2000)
    assert b.size == 1 and b.first.tolist() == list(range(11, 31)) and b.last.tolist() == list(range(11, 31))


@pytest.mark.parametrize("params", [{"limit": 0}, {"limit": 10_001}, {"max_points": 0}, {"since": -1}])
def test_history_parameters_out_of_range_are_a_422(params):
    with lab_client(create_app(fast())) as client:
        r = client.get("/api/history", params=params)
        assert r.status_code == 422 and next(iter(params)) in r.json()["message"]


def test_the_rest_history_pages_and_downsamples_a_real_run():
    """Through REST after 6 steps with a window of 2: pages of 4, then the rest; max_points=3."""
    with lab_client(create_app(fast(history_details=2))) as client:
        for _ in range(6):
            client.post("/api/learning/step")
        p = client.get("/api/history", params={"limit": 4}).json()
        assert p["total"] == 6 and p["next"] == 4 and len(p["iterations"]) == 4
        assert not any("targets" in e for e in p["iterations"])
        rest = client.get("/api/history", params={"since": 4}).json()["iterations"]
        assert [len(e["targets"]) for e in rest] == [2, 2] and rest[0]["iteration"] == 5
        pts = client.get("/api/history", params={"max_points": 3}).json()["iterations"]
        assert [(e["first_iteration"], e["last_iteration"]) for e in pts] == [(1, 2), (3, 4), (5, 6)]


def test_a_snapshot_holds_no_per_iteration_object_beyond_the_window():
    """After 40 iterations with a window of 5 and 3 stored time series, the snapshot's history is
    a view of numpy summaries plus 5 detailed entries, the published bodies hold the view (no
    list of entries), and no field of the snapshot grows past those bounds."""
    engine = Engine(fast(history_details=5, max_stored_iterations=3))
    engine.start()
    try:
        engine.call(c.Start())
        poll(lambda: engine.snapshot().iteration >= 40, 60)
        engine.call(c.Pause())
        s, bodies = engine.snapshot(), engine.bodies()
    finally:
        engine.stop()
    assert len(s.history.window) == 5 and isinstance(s.history.log.rows(0, 1), np.ndarray)
    assert all(isinstance(h, HistoryEntry) and len(h.targets) == 2 for h, _ in s.history.window)
    assert set(vars(bodies)) == {"state", "view"} and bodies.view is s.history
    for name, value in vars(s).items():
        if isinstance(value, tuple | dict) or hasattr(value, "keys"):
            assert len(value) <= 5, name
    assert len(s.archive) == 3 and len(json.loads(bodies.history())["iterations"]) == s.iteration


# --- pages of summaries, made once ------------------------------------------------------------------
def afresh(view: HistoryView) -> HistoryView:
    """The same history in a new log (no page made yet)."""
    log = view.log
    return HistoryLog.restored(view.rows(0, view.n), [h for h, _ in view.window], log.details, log._encode).view()


def test_a_page_read_again_is_byte_for_byte_the_page_made_afresh():
    """The first page read twice, and again after the log grew (a new total and next), is the body
    a new log of the same history makes."""
    log = run(3000, 100, spike=7, diverged=11)
    for _ in range(2):
        view = log.view()
        for params in ({"since": 0, "limit": 1000}, {"since": 1000, "limit": 1000}):
            assert serialize.history_page(view, **params) == serialize.history_page(afresh(view), **params)
        log.append(entry_of(len(log) + 1, (TargetResult(5e-3, 6e-3, None),)))


def remakes(monkeypatch) -> list[int]:
    """The first iteration of every summary segment serialized from now on."""
    made: list[int] = []
    original = serialize._summaries_json
    monkeypatch.setattr(serialize, "_summaries_json", lambda first, rows: made.append(first) or original(first, rows))
    return made


def test_the_first_page_is_made_once_while_a_client_reads_the_latest_with_a_stale_since(monkeypatch):
    """The soak's reads: twice a second the first page and the latest, whose ``since`` is sampled
    every 10 s, so its summary part stops at the moving details window. The first page is made
    once in 200 reads (the old cache kept those segments too, and remade it about every 8th)."""
    log = run(3000, 1000)
    made = remakes(monkeypatch)
    for read in range(200):
        if read % 20 == 0:
            latest_since = len(log) - 1000
        serialize.history_page(log.view(), 0, 1000)
        serialize.history_page(log.view(), latest_since, 1000)
        for _ in range(13):  # 27 iterations/s
            log.append(entry_of(len(log) + 1, (TargetResult(1e-3, 2e-3, None),)))
    assert made.count(1) == 1 and len(log.pages) == 1


def test_a_page_read_again_outlasts_pages_read_once():
    """Least recently read out first: a page read between others stays made past PAGES_KEPT others."""
    log = run(20_000, 10)
    view = log.view()
    for k in range(2 * serialize.PAGES_KEPT):
        serialize.history_page(view, 0, 100)
        serialize.history_page(view, 1000 * (k + 1), 100)
    assert len(log.pages) == serialize.PAGES_KEPT and (0, 100) in log.pages
    assert (1000, 1100) not in log.pages  # the least recently read went


def test_a_reset_is_not_served_the_pages_of_the_run_before():
    """After a reset (and other gains) the first page is the new run's, as a new log makes it."""
    with lab_client(create_app(fast(history_details=2))) as client:
        for _ in range(6):
            client.post("/api/learning/step")
        before = client.get("/api/history", params={"limit": 3}).content
        client.post("/api/learning/reset", json={"scope": "tp"})
        client.patch("/api/config", json={"gains": {"kp": 160.0}})
        for _ in range(6):
            client.post("/api/learning/step")
        after = client.get("/api/history", params={"limit": 3}).content
        view = client.app.state.engine.snapshot().history
    assert after != before and after == serialize.history_page(afresh(view), 0, 3)
