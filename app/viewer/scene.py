"""The 3D scene of the viewer: handles created once per robot, then updated from snapshots.

The planar arm moves in the z = 0 plane, seen from above at a slant; a 3-D arm stands on the
floor, seen from the front. Scene names are stable (``/arm/link1`` or ``/arm/urdf/...``,
``/targets/t0``, ``/wall``, ``/force``...) so that tests can find them in the page's three.js tree.
A robot switch (:meth:`Scene.set_robot`) removes the old robot's nodes, the targets and the teach
handle (their axes depend on the task dimension) and makes them again.
"""

from __future__ import annotations

import numpy as np
import viser

from app.engine.snapshot import Playback, Snapshot
from app.viewer.arm_drawing import ArmDrawing, PlanarDrawing, RobotView, as3, make_drawing

EE_COLOR = (230, 126, 34)
DESIRED_COLOR = (150, 150, 150)
ACTIVE_DESIRED_COLOR = (40, 40, 40)
ACTUAL_COLOR = (0, 158, 115)
TARGET_COLOR = (204, 51, 51)
ACTIVE_TARGET_COLOR = (230, 126, 34)
DEMO_COLOR = (155, 89, 182)
WALL_COLOR = (120, 144, 156)
FORCE_COLOR = (214, 39, 40)
BACKGROUND = np.array([255, 255, 255])
FORCE_SCALE = 1.0 / 300.0  # [m/N] drawn arrow length per newton
# Points drawn per path. Every thick line segment costs vertex work on each render, and headless
# software WebGL re-renders the whole scene for every arm update: 2800 segments (every control
# step of 8 targets) held the page at ~5 fps, ~300 segments let it draw at ~25 fps.
OTHER_PATH_POINTS = 20  # the inactive targets' desired paths
PATH_POINTS = 40  # the active desired path, the earlier actual paths, the demonstration
ACTUAL_STRIDE = 5  # the actual path so far: every 5th control step, plus the current one


def thin(path: np.ndarray, n: int) -> np.ndarray:
    """At most n points of a path, evenly spaced by index, first and last kept."""
    p = np.asarray(path)
    if len(p) <= n:
        return p
    return p[np.round(np.linspace(0, len(p) - 1, n)).astype(int)]


def quat_x_to(normal) -> tuple[float, float, float, float]:
    """wxyz quaternion of the rotation taking the x axis to ``normal`` (2 or 3 numbers)."""
    n = np.array(as3(normal))
    n /= np.linalg.norm(n)
    x = np.array([1.0, 0.0, 0.0])
    c = float(x @ n)
    if c < -1 + 1e-12:  # opposite: half a turn about z
        return (0.0, 0.0, 0.0, 1.0)
    axis = np.cross(x, n)
    w = 1.0 + c
    q = np.array([w, *axis]) / np.sqrt(w * w + axis @ axis)
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def polyline(path: np.ndarray, z: float = 0.0, closed: bool = False) -> np.ndarray:
    """Segments (N - 1, 2, 3) joining consecutive points (N, 2) or (N, 3) (a closed path also
    joins last to first); 2-D points are lifted to height z (layers of the planar drawing)."""
    p = np.asarray(path, float)
    if closed:
        p = np.vstack([p, p[:1]])
    if len(p) < 2:
        p = np.zeros((2, p.shape[1] if p.ndim == 2 else 2))
    p3 = p if p.shape[1] == 3 else np.column_stack([p, np.full(len(p), z)])
    return np.stack([p3[:-1], p3[1:]], axis=1).astype(np.float32)


def fade(color, amount: float) -> tuple[int, int, int]:
    """A color blended towards the background by amount in [0, 1]."""
    r, g, b = ((1 - amount) * np.asarray(color) + amount * BACKGROUND).tolist()
    return int(r), int(g), int(b)


def _same(a, b) -> bool:
    """Identity of two tuples' items (snapshots share unchanged arrays), recursively one level."""
    if a is None or b is None or len(a) != len(b):
        return False
    return all(
        x is y or (isinstance(x, tuple) and _same(x, y)) or (isinstance(x, int) and x == y)
        for x, y in zip(a, b, strict=True)
    )


def camera_of(view: RobotView) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(position, look_at) [m] of the camera: above the planar arm's plane at a slant, in front
    of a 3-D arm and to its right, looking at its workspace."""
    if view.d == 2:
        return (1.0, -0.9, 3.3), (1.0, 1.25, 0.0)
    return (1.05, -0.8, 0.75), (0.3, 0.0, 0.4)


class Scene:
    """All scene handles of the lab, for one robot at a time (:meth:`set_robot`)."""

    def __init__(self, server: viser.ViserServer, view: RobotView, on_drag, on_teach=None, n_previous: int = 4):
        s = server.scene
        self.server = server
        self.on_drag = on_drag  # j -> the callback of target j's gizmo
        self.on_teach = on_teach  # the teach handle's callback
        s.set_up_direction("+z")
        # No HDRI environment map (its prefiltering stalls software-WebGL pages for seconds) and no
        # shadows: a flat, diagram-like look that renders fast everywhere.
        s.configure_environment_map(None)
        s.configure_default_lights(enabled=True, cast_shadow=False)
        empty = polyline(np.zeros((2, 2)))
        self.desired_all = s.add_line_segments("/paths/desired", empty, DESIRED_COLOR, thickness=0.008)
        self.desired = s.add_line_segments("/paths/desired_active", empty, ACTIVE_DESIRED_COLOR, thickness=0.014)
        self.previous = [
            s.add_line_segments(
                f"/paths/previous{i}",
                empty,
                fade(ACTUAL_COLOR, 0.85 - 0.6 * i / max(n_previous - 1, 1)),
                thickness=0.01,
                visible=False,
            )
            for i in range(n_previous)
        ]
        self.actual = s.add_line_segments("/paths/actual", empty, ACTUAL_COLOR, thickness=0.02)
        self.demo = s.add_line_segments("/paths/demonstration", empty, DEMO_COLOR, thickness=0.02, visible=False)
        self.force = s.add_line_segments("/force", empty, FORCE_COLOR, thickness=0.04, visible=False)
        self.force_label = s.add_label("/force/label", "", visible=False, font_screen_scale=0.8)
        self._seen: dict = {}
        self.targets: list[viser.TransformControlsHandle] = []
        self.target_balls: list = []
        self._thickness = [
            (h, float(h.thickness))
            for h in (self.desired_all, self.desired, *self.previous, self.actual, self.demo, self.force)
        ]
        self.view = view
        self._build(view)

    # --- one robot's nodes: made at the start and again at each switch ---------------------------
    def _build(self, view: RobotView) -> None:
        s, z = self.server.scene, view.size  # z: the markers' scale, 1 on the planar arm's 1 m links
        three = view.d == 3
        if three:  # the floor under a 3-D arm; its paths in space
            self.grid = s.add_grid(
                "/grid", width=2.0, height=2.0, cell_size=0.1, section_size=0.5,
                cell_color=(225, 228, 232), section_color=(190, 194, 200),
            )  # fmt: skip
        else:
            self.grid = s.add_grid(
                "/grid", width=5.0, height=4.0, position=(1.0, 1.25, -0.06), cell_size=0.25, section_size=1.0,
                cell_color=(225, 228, 232), section_color=(190, 194, 200),
            )  # fmt: skip
        self.arm: ArmDrawing = make_drawing(self.server, view)
        self.ee = s.add_icosphere("/arm/ee", radius=0.05 * z, color=EE_COLOR)
        wall = (0.004, 0.5, 0.5) if three else (0.05, 3.0, 0.35)  # [m], the plane as a thin box
        self.wall = s.add_box("/wall", color=WALL_COLOR, dimensions=wall, opacity=0.6 if three else 0.8, visible=False)
        for h, thickness in self._thickness:  # lines thinner on a smaller robot, still seen from afar
            h.thickness = thickness * max(z, 0.4)
        self.view = view
        axes = (True, True, three)  # all three axes on a 3-D robot, in the plane on the planar one
        self._axes = axes
        self.teach = s.add_transform_controls(
            "/teach", scale=0.45 * z, active_axes=axes, disable_rotations=True, depth_test=False, visible=False
        )
        self.teach_ball = s.add_icosphere("/teach/ball", radius=0.07 * z, color=DEMO_COLOR)
        if self.on_teach is not None:
            self.teach.on_update(self.on_teach)

    def set_robot(self, view: RobotView) -> None:
        """Draw another robot: the old robot's nodes, the targets and the teach handle removed,
        the new ones made; everything is sent again at the next update. On the loop."""
        for h in (
            self.arm,
            self.ee,
            self.wall,
            self.grid,
            self.teach_ball,
            self.teach,
            *self.target_balls,
            *self.targets,
        ):
            h.remove()
        self.targets, self.target_balls = [], []
        self._build(view)
        self.forget()

    @property
    def links(self) -> list:
        """The planar arm's link boxes (none for a URDF arm)."""
        return self.arm.links if isinstance(self.arm, PlanarDrawing) else []

    # --- targets: a pool that grows when the lab has more targets, extras hidden -----------------
    def ensure_targets(self, n: int, on_drag=None) -> None:
        s, z = self.server.scene, self.view.size
        while len(self.targets) < n:
            j = len(self.targets)
            tc = s.add_transform_controls(
                f"/targets/t{j}",
                scale=0.4 * z,  # about 55 px on a 1000 px wide page (0.22 was ~30 px): easy to grab
                active_axes=self._axes,
                disable_rotations=True,
                disable_sliders=False,
                depth_test=False,
            )
            ball = s.add_icosphere(f"/targets/t{j}/ball", radius=0.08 * z, color=TARGET_COLOR)
            tc.on_update((on_drag or self.on_drag)(j))
            self.targets.append(tc)
            self.target_balls.append(ball)
        for j, tc in enumerate(self.targets):
            tc.visible = j < n

    def update_static(self, snap: Snapshot, dragging: set[int]) -> None:
        """Paths, targets and wall: only what differs from the last call is sent to the browsers."""
        seen = self._seen
        desired = (snap.desired, snap.active_target)
        if not _same(seen.get("desired"), desired):
            seen["desired"] = desired
            self.desired_all.points = np.concatenate(
                [polyline(thin(d, OTHER_PATH_POINTS), -0.01, closed=True) for d in snap.desired]
            )
            self.desired.points = polyline(thin(snap.desired[snap.active_target], PATH_POINTS), -0.005, closed=True)
        if not _same(seen.get("previous"), snap.previous_paths):
            seen["previous"] = snap.previous_paths
            for i, h in enumerate(self.previous):
                k = len(snap.previous_paths) - len(self.previous) + i
                if 0 <= k < len(snap.previous_paths):
                    h.points = polyline(thin(snap.previous_paths[k], PATH_POINTS), -0.008)
                    h.visible = True
                else:
                    h.visible = False
        targets = (snap.targets, snap.active_target, frozenset(dragging))
        if seen.get("targets") != targets:
            seen["targets"] = targets
            for j, target in enumerate(snap.targets):
                if j not in dragging:
                    self.targets[j].position = as3(target)
                self.target_balls[j].color = ACTIVE_TARGET_COLOR if j == snap.active_target else TARGET_COLOR
        if seen.get("demo") is not snap.demonstration:
            seen["demo"] = snap.demonstration
            if snap.demonstration is not None:
                self.demo.points = polyline(thin(snap.demonstration, PATH_POINTS), 0.01, closed=True)
            self.demo.visible = snap.demonstration is not None
        w = snap.wall
        if seen.get("wall") != w:
            seen["wall"] = w
            self.wall.visible = w.enabled
            x, y, z = as3(w.point)
            self.wall.position = (x, y, z if len(w.point) == 3 else 0.1)
            self.wall.wxyz = quat_x_to(w.normal)

    def forget(self) -> None:
        """Send everything again at the next update (after a refused drag, for example)."""
        self._seen = {}

    def update_arm(self, q: np.ndarray | None, points: np.ndarray) -> None:
        """The robot at posture q [rad] (n,), whose points are ``points`` [m] (n + 1, d)."""
        self.arm.show(q, points)
        self.ee.position = as3(points[-1])

    def update_motion(self, pb: Playback | None, k: int, rest: np.ndarray, rest_q: np.ndarray | None = None) -> None:
        """The arm at step k of the playback, the actual path so far and the contact force (the strongest
        of the steps the playback passed since the last frame, :func:`_strongest_since`); nothing
        is sent while that does not change (a finished live playback, the rest posture), so a
        still arm costs the browsers no frames (each update makes viser's page render for 250 ms).
        ``rest``: the arm's points at rest, ``rest_q`` its posture (what a URDF drawing needs)."""
        last = self._seen.get("motion")
        if last is not None and last[0] is pb and (last[1] == k if pb is not None else np.array_equal(last[1], rest)):
            return
        self._seen["motion"] = (pb, k if pb is not None else rest)
        if pb is None:
            self.update_arm(rest_q, rest)
            self.actual.visible = False
            self.force.visible = self.force_label.visible = False
            return
        ex = pb.execution
        self.update_arm(ex.q[k], pb.points[k])
        self.actual.points = polyline(np.vstack([ex.y[:k:ACTUAL_STRIDE], ex.y[k : k + 1]]), 0.005)
        self.actual.visible = True
        j = _strongest_since(ex.force, last[1] if last is not None and last[0] is pb else None, k)
        f = ex.force[j]
        mag = float(np.linalg.norm(f))
        if mag > 1e-6:
            tip = ex.y[j]
            end = tip + f * FORCE_SCALE * self.view.size
            self.force.points = polyline(np.array([tip, end]), 0.05)
            x, y, z = as3(end)
            self.force_label.position = (x, y, z if len(end) == 3 else 0.1)
            self.force_label.text = f"{mag:.0f} N"
        self.force.visible = self.force_label.visible = mag > 1e-6


def _strongest_since(force: np.ndarray, shown: int | None, k: int) -> int:
    """The step with the largest contact force among those the playback passed since step
    ``shown`` was drawn (up to k, across the loop's end; None: k alone). A frame shows one step
    in several (30 Hz against 100 steps per second of playback), and an impact can be shorter
    than that: a wall touched for 2 steps went unseen for good when the frames fell in step
    with the loop, which repeats every 2 s."""
    if shown is None or shown == k:
        return k
    passed = np.arange(shown + 1, k + 1) if k > shown else np.r_[np.arange(shown + 1, len(force)), np.arange(k + 1)]
    sq = np.einsum("ij,ij->i", force[passed], force[passed])
    return int(passed[np.argmax(sq)]) if sq.max() > 0 else k  # no contact passed: the step itself
