"""The viewer on a 3-D robot, without a browser: the Panda drawn with its meshes at the lab's
posture, targets and the wall in 3-D, a still arm silent, a robot switch rebuilding the scene."""

from __future__ import annotations

import time

import numpy as np
import pytest
from support import fast, poll, positions_sent, step_and_wait_until_still, viewer_lab

from app.engine import commands as c
from app.engine.changes import RobotChange, WallChange
from app.viewer.arm_drawing import PlanarDrawing, UrdfDrawing
from app.viewer.scene import quat_x_to
from app.viewer.viewer import playback_step
from cmp.robots import available

pytestmark = pytest.mark.skipif(not available("panda"), reason="needs example-robot-data (cmp-lab[robots])")


@pytest.fixture
def panda():
    """A lab that started on the Panda, its viewer drawing without a browser."""
    engine, viewer = viewer_lab(fast(viewer=True, robot="panda"))
    yield engine, viewer
    viewer.stop()
    engine.stop()


def nodes(viewer, prefix: str) -> list[str]:
    """Names of the viewer's scene nodes under ``prefix``."""
    return [name for name in viewer.server.scene._handle_from_node_name if name.startswith(prefix)]


def tcp(viewer) -> np.ndarray:
    """Where the drawn Panda's hand TCP is [m]: the meshes' own kinematics (yourdfpy's)."""
    return viewer.scene.arm.urdf._urdf.get_transform("panda_hand_tcp")[:3, 3]


def test_the_panda_is_drawn_with_its_meshes_at_the_labs_posture(panda):
    """A Panda lab draws the URDF's meshes (no planar links); at rest and along a playback the
    meshes' hand is where the lab's end effector is (joints mapped by name, fingers locked)."""
    engine, viewer = panda
    assert isinstance(viewer.scene.arm, UrdfDrawing) and viewer.scene.links == []
    assert len(nodes(viewer, "/arm/urdf/visual/")) > 10 and not nodes(viewer, "/arm/link")
    poll(lambda: viewer.frames > 3)
    snap = engine.snapshot()
    assert np.linalg.norm(tcp(viewer) - snap.rest_points[-1]) < 1e-6
    cfg = viewer.scene.arm.configuration(snap.rest_q)
    assert cfg[-1] == 0.0 and len(cfg) == 8  # yourdfpy's 7 arm joints and the mimicked finger
    engine.call(c.Step())
    pb = poll(lambda: engine.snapshot().playback)
    poll(lambda: viewer.frames > 10)
    k = playback_step(pb, time.monotonic())
    assert np.min(np.linalg.norm(pb.points[:, -1] - tcp(viewer), axis=1)) < 1e-6, k
    assert np.min(np.linalg.norm(pb.points[:, -1] - np.asarray(viewer.scene.ee.position), axis=1)) < 1e-6


def test_targets_and_the_wall_are_placed_in_3d(panda):
    """Every target's gizmo is at its 3-D position with all three axes active; the wall is a
    plane through its point, facing its normal."""
    engine, viewer = panda
    snap = engine.snapshot()
    gizmos = viewer.scene.targets
    poll(lambda: len(gizmos) >= 2 and all(np.allclose(gizmos[j].position, t) for j, t in enumerate(snap.targets)))
    assert all(t.active_axes == (True, True, True) for t in viewer.scene.targets)
    normal = (-0.8, 0.0, 0.6)  # a plane in front of the arm, tilted
    engine.call(c.Configure(wall=WallChange(enabled=True, point=(0.45, 0.1, 0.45), normal=normal)))
    poll(lambda: viewer.scene.wall.visible)
    assert np.allclose(viewer.scene.wall.position, (0.45, 0.1, 0.45))
    assert np.allclose(viewer.scene.wall.wxyz, quat_x_to(normal))


def test_a_still_panda_sends_the_browsers_nothing(monkeypatch):
    """A finished live playback on the Panda: frames send no node position (the meshes' joint
    frames, the end effector) until the arm moves again."""
    engine, viewer = viewer_lab(fast(viewer=True, robot="panda", pace="live", realtime=True, speed=100.0))
    try:
        step_and_wait_until_still(engine, viewer)
        handle = viewer.scene.ee
        every_node = next(k for k in type(handle).__mro__ if "position" in vars(k))  # every node's position
        sent = positions_sent(viewer, monkeypatch, every_node)
    finally:
        viewer.stop()
        engine.stop()
    assert sent == []


def test_switching_robots_rebuilds_the_scene():
    """planar3 -> panda -> planar3 by the engine's command: each switch removes the old robot's
    nodes and draws the new one, with targets of its task dimension and a TP chart per joint;
    the viewer stays healthy."""
    engine, viewer = viewer_lab(fast(viewer=True))
    try:
        assert isinstance(viewer.scene.arm, PlanarDrawing)
        engine.call(c.Configure(robot=RobotChange(model="panda")))
        poll(lambda: isinstance(viewer.scene.arm, UrdfDrawing), timeout=20)
        assert not nodes(viewer, "/arm/link") and nodes(viewer, "/arm/urdf/visual/")
        snap = engine.snapshot()
        poll(lambda: viewer.scene.targets and np.allclose(viewer.scene.targets[0].position, snap.targets[0]))
        assert viewer.panels.robot.value == "panda"
        poll(lambda: [h.visible for h in viewer.plots.tp] == [True] * 7)  # a TP chart per joint
        engine.call(c.Configure(robot=RobotChange(model="planar3")))
        poll(lambda: isinstance(viewer.scene.arm, PlanarDrawing), timeout=20)
        assert not nodes(viewer, "/arm/urdf") and nodes(viewer, "/arm/link1")
        poll(lambda: viewer.scene.targets and viewer.scene.targets[0].active_axes == (True, True, False))
        poll(lambda: viewer.panels.robot.value == "planar3")
        poll(lambda: [h.visible for h in viewer.plots.tp] == [True] * 3 + [False] * 4)
        poll(lambda: viewer.frames > 5)
        assert viewer.last_error is None
    finally:
        viewer.stop()
        engine.stop()


def test_a_path_taught_in_3d_becomes_the_dmp(panda):
    """A timed 3-D path given to the teach handler is learned on the Panda."""
    engine, viewer = panda
    y0 = np.asarray(engine.snapshot().desired[0][0])
    t = np.linspace(0, 1.5, 80)
    s = t / t[-1]
    path = np.column_stack([t, y0[0] + 0.0 * s, y0[1] + 0.1 * s, y0[2] + 0.08 * np.sin(np.pi * s)])
    viewer.learn_path(path)
    poll(lambda: engine.snapshot().demonstration is not None, timeout=20)
    assert engine.snapshot().demonstration.shape[1] == 3
