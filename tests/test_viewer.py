"""Viewer without a browser: it binds to 127.0.0.1 on a free port, draws frames from snapshots,
and turns widget changes and drags into engine commands."""

from __future__ import annotations

import numpy as np
import pytest
from support import fast, poll, positions_sent, step_and_wait_until_still, viewer_lab

from app.engine import commands as c
from app.engine.changes import GainsChange, WallChange
from app.engine.engine import Engine
from app.viewer.viewer import Viewer, playback_step

SETTINGS = fast(viewer=True)


@pytest.fixture
def lab():
    engine, viewer = viewer_lab(SETTINGS)
    yield engine, viewer
    viewer.stop()
    engine.stop()


def test_viewer_binds_to_localhost_on_a_free_port(lab):
    """Port 0 picks a free port; the server listens on 127.0.0.1."""
    _, viewer = lab
    assert viewer.port > 0 and viewer.server.get_host() == "127.0.0.1"


def test_render_loop_runs_and_follows_learning(lab):
    """Frames are drawn; after a step the scene's arm is at the playback's posture."""
    engine, viewer = lab
    poll(lambda: viewer.frames > 3)
    engine.call(c.Step())
    poll(lambda: viewer.frames > 10)
    assert viewer.last_error is None
    snap = engine.snapshot()
    assert snap.playback is not None
    ee = viewer.scene.ee.position
    assert np.min(np.linalg.norm(snap.playback.points[:, -1] - np.asarray(ee[:2]), axis=1)) < 1e-6


def test_a_setting_beyond_its_slider_starts_the_viewer_shown_clipped():
    """--speed 50 is a valid setting (up to 100) beyond the slider's working range (to 16): the
    viewer starts, its slider shows 16, and the engine keeps 50 (viser refuses an initial value
    outside the range, and the lab did not start)."""
    settings = fast(viewer=True, speed=50.0)
    engine = Engine(settings)
    engine.start()
    try:
        viewer = Viewer(engine, settings)
        assert viewer.panels.speed.value == viewer.panels.speed.max == 16.0
        assert engine.snapshot().speed == 50.0
        viewer.server.stop()
    finally:
        engine.stop()


def test_a_still_arm_sends_the_browsers_nothing(monkeypatch):
    """A live playback that has ended holds its last posture: after it, frames send no scene
    update (each would make the page render for 250 ms), until the arm moves again."""
    engine, viewer = viewer_lab(fast(viewer=True, pace="live", realtime=True, speed=100.0))
    links = viewer.scene.links[0]
    try:
        step_and_wait_until_still(engine, viewer)
        sent = positions_sent(viewer, monkeypatch, type(links))
    finally:
        viewer.stop()
        engine.stop()
    assert sent == []


def test_status_text_shows_iteration_and_error(lab):
    """The panel's status markdown shows the iteration counter and the RMS error."""
    engine, viewer = lab
    engine.call(c.Step())
    poll(lambda: "Iteration 1" in viewer.panels.status.content and "mm" in viewer.panels.status.content)


def test_engine_changes_are_written_into_the_widgets(lab):
    """A gain set through the engine appears in its slider, without a command sent back."""
    engine, viewer = lab
    engine.call(c.Configure(gains=GainsChange(kp=222.0)))
    poll(lambda: viewer.panels.gains["kp"].value == 222.0)
    assert engine.snapshot().gains.kp == 222.0


def test_wall_appears_in_the_scene(lab):
    """Enabling the wall in the engine makes the wall box visible."""
    engine, viewer = lab
    engine.call(c.Configure(wall=WallChange(enabled=True)))
    poll(lambda: viewer.scene.wall.visible)


def test_a_taught_path_becomes_the_dmp(lab):
    """A timed path given to the teach handler is learned: the snapshot shows a demonstration."""
    engine, viewer = lab
    t = np.linspace(0, 1.5, 80)
    s = t / t[-1]
    path = np.column_stack([t, 1.0 + 0.6 * s, 1.5 + 0.3 * np.sin(np.pi * s)])
    viewer.learn_path(path)
    poll(lambda: engine.snapshot().demonstration is not None)
    poll(lambda: "fit error" in viewer.panels.teach_info.content)
    assert "smoothed (cut-off" in viewer.panels.teach_info.content
    viewer.panels._undo()  # what the Undo demonstration button does
    poll(lambda: "Undone: target 0" in viewer.panels.teach_info.content)
    assert engine.snapshot().demonstration is None


def test_playback_step_follows_real_time_and_loops_in_fast_pace():
    """Live: the step grows with time x speed and stops at the end; fast: it wraps around."""
    from app.engine.snapshot import Playback

    class Ex:
        t = np.arange(100) * 0.01

    live = Playback(0, 1, Ex(), np.zeros((100, 4, 2)), started_at=10.0, speed=2.0)
    assert playback_step(live, 10.25) == 50 and playback_step(live, 99.0) == 99
    fast = Playback(0, 1, Ex(), np.zeros((100, 4, 2)), started_at=None, speed=1.0)
    assert playback_step(fast, 0.505) == 50 and playback_step(fast, 1.005) == 0  # one period: 1 s
    assert playback_step(fast, 12.345) == playback_step(fast, 0.345) == 34


@pytest.mark.slow
def test_collision_test_button_shows_both_impulses_and_the_force_plot(lab):
    """The Wall panel's collision test runs through the engine: CMP vs high-gain impulses, force plot."""
    engine, viewer = lab
    engine.call(c.Step())
    test = viewer.panels.collision
    result = viewer.loop.run(test.run())  # the button's action, on viser's loop
    assert result is not None
    assert result["high_gain"]["impulse_Ns"] > result["cmp"]["impulse_Ns"] > 0
    assert "CMP" in test.info.content and "high gain" in test.info.content
    j, it = engine.snapshot().active_target, engine.snapshot().iteration
    assert result["target"] == j
    assert f"Target {j} (as the API counts, from 0), TP after iteration {it}" in test.info.content
    t, f_cmp, f_hg = test.plot.data
    assert test.plot.visible and len(t) == len(f_cmp) == len(f_hg) and max(f_hg) > 0
    assert not test.button.disabled


def test_the_start_banner_prints_the_labs_url_last_and_no_viser_box(capsys):
    """With the viewer on, the last line printed at start is the framed lab URL (port of the REST
    app); viser's own box (advertising only the viewer's port) is not printed."""
    from fastapi.testclient import TestClient

    from app.main import create_app
    from app.settings import Settings

    settings = Settings(viewer=True, viewer_port=0, realtime=False, pace="fast", n_targets=1, announce=True)
    with TestClient(create_app(settings)):
        pass
    out = [line for line in capsys.readouterr().out.splitlines() if line.strip()]
    start = max(i for i, line in enumerate(out) if "CMP Lab" in line)
    assert f"http://localhost:{settings.port}/" in out[start] and out[start + 1].strip().startswith("+-")
    assert not any("viser" in line and "HTTP" in line for line in out) and not any("╭" in line for line in out)


def test_the_error_charts_x_frame_covers_the_run_and_moves_only_at_round_numbers():
    """The error chart's x range is fixed by the viewer, 1 to the next round number at or above
    the last iteration: it always shows the whole run (viser's client kept an auto-ranged x at its
    relative bounds, so a chart first drawn with one point stayed framed at iteration 1 as the Panda
    lab learned on); past ten iterations it is rebuilt only when the run crosses 20, 50, 100, ..."""
    from app.viewer.plots import error_scales

    def top(n: float) -> float:
        return error_scales(n)["x"]["range"][1]

    assert [top(n) for n in (1, 3, 7, 10, 11, 43, 51, 10_000)] == [2, 3, 7, 10, 20, 50, 100, 10_000]
    assert top(23_456) == 30_000 and all(error_scales(n)["x"]["auto"] is False for n in (1, 99))
    assert all(top(n) >= n for n in range(1, 3000, 7))
    assert error_scales(12) == error_scales(19)  # the same frame: no rebuild between round numbers
