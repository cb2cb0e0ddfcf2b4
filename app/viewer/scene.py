"""The 3D scene of the viewer: handles created once, then updated from snapshots.

The arm moves in the z = 0 plane, seen from above at a slant. Scene names are stable
(``/arm/link1``, ``/targets/t0``, ``/wall``, ``/force``...) so that tests can find them in the
page's three.js tree.
"""

from __future__ import annotations

import numpy as np
import viser

from app.engine.snapshot import Playback, Snapshot

LINK_COLOR = (52, 101, 164)
JOINT_COLOR = (46, 52, 64)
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


def quat_z(angle: float) -> tuple[float, float, float, float]:
    """wxyz quaternion of a rotation by angle [rad] about z."""
    return (float(np.cos(angle / 2)), 0.0, 0.0, float(np.sin(angle / 2)))


def polyline(path: np.ndarray, z: float = 0.0, closed: bool = False) -> np.ndarray:
    """Segments (N - 1, 2, 3) joining consecutive 2D points (a closed path also joins last to first)."""
    p = np.asarray(path, float)
    if closed:
        p = np.vstack([p, p[:1]])
    if len(p) < 2:
        p = np.zeros((2, 2))
    p3 = np.column_stack([p, np.full(len(p), z)])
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


class Scene:
    """All scene handles of the lab."""

    def __init__(self, server: viser.ViserServer, n_links: int, n_previous: int = 4):
        s = server.scene
        self.server = server
        s.set_up_direction("+z")
        # No HDRI environment map (its prefiltering stalls software-WebGL pages for seconds) and no
        # shadows: a flat, diagram-like look that renders fast everywhere.
        s.configure_environment_map(None)
        s.configure_default_lights(enabled=True, cast_shadow=False)
        s.add_grid(
            "/grid",
            width=5.0,
            height=4.0,
            position=(1.0, 1.25, -0.06),
            cell_size=0.25,
            section_size=1.0,
            cell_color=(225, 228, 232),
            section_color=(190, 194, 200),
        )
        s.add_box("/arm/base", color=JOINT_COLOR, dimensions=(0.3, 0.3, 0.1), position=(0.0, 0.0, -0.05))
        self.links = [
            s.add_box(f"/arm/link{i + 1}", color=LINK_COLOR, dimensions=(1.0, 0.07, 0.05)) for i in range(n_links)
        ]
        self.joints = [s.add_icosphere(f"/arm/joint{i + 1}", radius=0.065, color=JOINT_COLOR) for i in range(n_links)]
        self.ee = s.add_icosphere("/arm/ee", radius=0.05, color=EE_COLOR)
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
        self.wall = s.add_box("/wall", color=WALL_COLOR, dimensions=(0.05, 3.0, 0.35), opacity=0.8, visible=False)
        self.force = s.add_line_segments("/force", empty, FORCE_COLOR, thickness=0.04, visible=False)
        self.force_label = s.add_label("/force/label", "", visible=False, font_screen_scale=0.8)
        self._seen: dict = {}
        self.targets: list[viser.TransformControlsHandle] = []
        self.target_balls: list = []
        self.teach = s.add_transform_controls(
            "/teach",
            scale=0.45,
            active_axes=(True, True, False),
            disable_rotations=True,
            depth_test=False,
            visible=False,
        )
        s.add_icosphere("/teach/ball", radius=0.07, color=DEMO_COLOR)

    # --- targets: a pool that grows when the lab has more targets, extras hidden -----------------
    def ensure_targets(self, n: int, on_drag) -> None:
        s = self.server.scene
        while len(self.targets) < n:
            j = len(self.targets)
            tc = s.add_transform_controls(
                f"/targets/t{j}",
                scale=0.4,  # about 55 px on a 1000 px wide page (0.22 was ~30 px): easy to grab
                active_axes=(True, True, False),
                disable_rotations=True,
                disable_sliders=False,
                depth_test=False,
            )
            ball = s.add_icosphere(f"/targets/t{j}/ball", radius=0.08, color=TARGET_COLOR)
            tc.on_update(on_drag(j))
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
            for j, (x, y) in enumerate(snap.targets):
                if j not in dragging:
                    self.targets[j].position = (x, y, 0.0)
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
            self.wall.position = (w.point[0], w.point[1], 0.1)
            self.wall.wxyz = quat_z(float(np.arctan2(w.normal[1], w.normal[0])))

    def forget(self) -> None:
        """Send everything again at the next update (after a refused drag, for example)."""
        self._seen = {}

    def update_arm(self, points: np.ndarray) -> None:
        """Links as boxes between consecutive joint points (n + 1, 2)."""
        for i, link in enumerate(self.links):
            a, b = points[i], points[i + 1]
            d = b - a
            link.position = (float((a[0] + b[0]) / 2), float((a[1] + b[1]) / 2), 0.0)
            link.wxyz = quat_z(float(np.arctan2(d[1], d[0])))
            link.scale = (float(np.hypot(*d)), 1.0, 1.0)
            self.joints[i].position = (float(a[0]), float(a[1]), 0.0)
        self.ee.position = (float(points[-1][0]), float(points[-1][1]), 0.0)

    def update_motion(self, pb: Playback | None, k: int, rest: np.ndarray) -> None:
        """The arm at step k of the playback, the actual path so far and the contact force; nothing
        is sent while that does not change (a finished live playback, the rest posture), so a
        still arm costs the browsers no frames (each update makes viser's page render for 250 ms)."""
        last = self._seen.get("motion")
        if last is not None and last[0] is pb and (last[1] == k if pb is not None else np.array_equal(last[1], rest)):
            return
        self._seen["motion"] = (pb, k if pb is not None else rest)
        if pb is None:
            self.update_arm(rest)
            self.actual.visible = False
            self.force.visible = self.force_label.visible = False
            return
        ex = pb.execution
        self.update_arm(pb.points[k])
        self.actual.points = polyline(np.vstack([ex.y[:k:ACTUAL_STRIDE], ex.y[k : k + 1]]), 0.005)
        self.actual.visible = True
        f = ex.force[k]
        mag = float(np.hypot(*f))
        if mag > 1e-6:
            tip = ex.y[k]
            self.force.points = polyline(np.array([tip, tip + f * FORCE_SCALE]), 0.05)
            self.force_label.position = (float(tip[0] + f[0] * FORCE_SCALE), float(tip[1] + f[1] * FORCE_SCALE), 0.1)
            self.force_label.text = f"{mag:.0f} N"
        self.force.visible = self.force_label.visible = mag > 1e-6
