"""The robot drawn as itself: the planar arm's boxes, or a URDF arm's meshes through viser.

A drawing is made once per robot (:func:`view_of` on a worker thread reads the URDF and its
meshes, about 0.3-0.6 s for the Panda; the drawing itself is made on viser's loop) and then only
posed: :meth:`show` takes the posture q [rad] (n,) and the arm's points [m] (n + 1, d) from
:meth:`cmp.robot.Robot.points`. Every node lives under ``/arm``: ``/arm/link1``... for the planar
arm, ``/arm/urdf/visual/<link path>`` for a URDF arm (viser's :class:`~viser.extras.ViserUrdf`),
``/arm/sticks`` when a URDF's meshes could not be loaded. :meth:`remove` takes them all away.

Pinocchio and yourdfpy count joints differently (the Panda: 7 arm joints after locking the
fingers, yourdfpy 8 actuated joints, the second finger mimicking the first), so a posture is
mapped by joint name: the robot's joints from q, the locked joints at their locked value.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import viser

from cmp.robot import Drawing

log = logging.getLogger(__name__)

LINK_COLOR = (52, 101, 164)
JOINT_COLOR = (46, 52, 64)


@dataclass(frozen=True, eq=False)
class RobotView:
    """What the scene needs to know of a robot: which one (``key``, :func:`robot_key`), its task
    dimension d, its joints n (the planar drawing: its links), how to draw it and the size of the
    lab's markers [m] (1 for the planar arm's 1 m links). urdf: yourdfpy's model with its meshes,
    or None (the planar arm, or meshes that failed to load: ``error`` says why)."""

    key: tuple
    d: int
    n: int
    drawing: Drawing
    size: float
    urdf: Any = None
    error: str | None = None

    @property
    def name(self) -> str:
        return str(self.key[0])


def package_handler(fname: str, dirs: tuple[str, ...], urdf_dir: Path) -> str:
    """A mesh file name of the URDF as a path: ``package://`` under one of ``dirs``, relative
    paths under the URDF's folder."""
    if fname.startswith("package://"):
        rel = fname[len("package://") :]
        for d in dirs:
            if (Path(d) / rel).exists():
                return str(Path(d) / rel)
        return str(Path(dirs[0]) / rel) if dirs else rel
    if fname.startswith("file://"):
        return fname[len("file://") :]
    return fname if Path(fname).is_absolute() else str(urdf_dir / fname)


def load_urdf_meshes(drawing: Drawing):
    """yourdfpy's model of the drawing's URDF with its visual meshes (blocking: off the loop)."""
    import yourdfpy

    assert drawing.urdf is not None
    path = Path(drawing.urdf)
    return yourdfpy.URDF.load(
        str(path),
        build_scene_graph=True,
        load_meshes=True,
        build_collision_scene_graph=False,
        load_collision_meshes=False,
        filename_handler=partial(package_handler, dirs=drawing.package_dirs, urdf_dir=path.parent),
    )


def as3(p) -> tuple[float, float, float]:
    """A 2- or 3-number point as (x, y, z) floats (z = 0 in the planar arm's plane)."""
    v = [float(x) for x in np.asarray(p, float).ravel()[:3]]
    return (v[0], v[1], v[2] if len(v) > 2 else 0.0)


def quat_z(angle: float) -> tuple[float, float, float, float]:
    """wxyz quaternion of a rotation by angle [rad] about z."""
    return (float(np.cos(angle / 2)), 0.0, 0.0, float(np.sin(angle / 2)))


class ArmDrawing(Protocol):
    def show(self, q: np.ndarray | None, points: np.ndarray) -> None: ...

    def remove(self) -> None: ...


class PlanarDrawing:
    """The planar arm: a base, a box per link between consecutive joint points, a ball per joint."""

    def __init__(self, server: viser.ViserServer, n_links: int):
        s = server.scene
        self.base = s.add_box("/arm/base", color=JOINT_COLOR, dimensions=(0.3, 0.3, 0.1), position=(0.0, 0.0, -0.05))
        self.links = [
            s.add_box(f"/arm/link{i + 1}", color=LINK_COLOR, dimensions=(1.0, 0.07, 0.05)) for i in range(n_links)
        ]
        self.joints = [s.add_icosphere(f"/arm/joint{i + 1}", radius=0.065, color=JOINT_COLOR) for i in range(n_links)]

    def show(self, q: np.ndarray | None, points: np.ndarray) -> None:
        """Links as boxes between consecutive joint points (n + 1, 2)."""
        for i, link in enumerate(self.links):
            a, b = points[i], points[i + 1]
            d = b - a
            link.position = (float((a[0] + b[0]) / 2), float((a[1] + b[1]) / 2), 0.0)
            link.wxyz = quat_z(float(np.arctan2(d[1], d[0])))
            link.scale = (float(np.hypot(*d)), 1.0, 1.0)
            self.joints[i].position = (float(a[0]), float(a[1]), 0.0)

    def remove(self) -> None:
        for h in [self.base, *self.links, *self.joints]:
            h.remove()


class UrdfDrawing:
    """A URDF arm with its meshes (viser's ViserUrdf under ``/arm/urdf``), posed by joint name."""

    def __init__(self, server: viser.ViserServer, view: RobotView):
        from viser.extras import ViserUrdf

        self.root = server.scene.add_frame("/arm/urdf", show_axes=False)
        self.urdf = ViserUrdf(server, view.urdf, root_node_name="/arm/urdf")
        names = self.urdf.get_actuated_joint_names()
        own = {name: i for i, name in enumerate(view.drawing.joint_names)}
        locked = dict(view.drawing.locked)
        self._cfg = np.array([locked.get(name, 0.0) for name in names], float)
        self._slots = np.array([i for i, name in enumerate(names) if name in own], int)
        self._from = np.array([own[name] for name in names if name in own], int)

    def configuration(self, q: np.ndarray) -> np.ndarray:
        """yourdfpy's configuration of Pinocchio's posture q (mapped by joint name)."""
        cfg = self._cfg.copy()
        cfg[self._slots] = np.asarray(q, float)[self._from]
        return cfg

    def show(self, q: np.ndarray | None, points: np.ndarray) -> None:
        if q is not None:
            self.urdf.update_cfg(self.configuration(q))

    def remove(self) -> None:
        self.root.remove()  # and every frame and mesh of the URDF under it


class SticksDrawing:
    """A 3-D arm whose meshes did not load: segments between its points."""

    def __init__(self, server: viser.ViserServer, size: float):
        self.sticks = server.scene.add_line_segments(
            "/arm/sticks", np.zeros((1, 2, 3), np.float32), LINK_COLOR, thickness=0.1 * size
        )

    def show(self, q: np.ndarray | None, points: np.ndarray) -> None:
        p = np.array([as3(x) for x in points], np.float32)
        self.sticks.points = np.stack([p[:-1], p[1:]], axis=1)

    def remove(self) -> None:
        self.sticks.remove()


def make_drawing(server: viser.ViserServer, view: RobotView) -> ArmDrawing:
    """The drawing of a robot (on viser's loop: it creates scene nodes)."""
    if view.d == 2:
        return PlanarDrawing(server, view.n)
    if view.urdf is not None:
        return UrdfDrawing(server, view)
    return SticksDrawing(server, view.size)


def robot_key(snap) -> tuple:
    """Which robot a snapshot shows: (model, ee_frame, package_dir)."""
    r = snap.robot
    return (r.model, r.ee_frame, r.package_dir)


def view_of(snap) -> RobotView:
    """The view of the snapshot's robot, its meshes loaded (blocking: a worker's job, or the
    viewer's start)."""
    r, drawing = snap.robot, snap.drawing
    n = len(snap.rest_points) - 1 if r.task_dim == 2 else r.joints  # the planar drawing's links
    size = 1.0 if r.task_dim == 2 else 0.25
    view = RobotView(robot_key(snap), r.task_dim, n, drawing, size)
    if drawing.urdf is None:
        return view
    try:
        return replace(view, urdf=load_urdf_meshes(drawing))
    except Exception as exc:  # noqa: BLE001 - drawn as sticks instead, and said so
        log.warning("meshes of %s not loaded: %s", drawing.urdf, exc)
        return replace(view, error=f"meshes not loaded: {exc}")
