"""The viewer's control panels: every widget sends an engine command, and follows the snapshot.

Callbacks come from :class:`app.viewer.actions.Actions`: they run on viser's event loop, refuse
a locked tab (see :mod:`app.viewer.access`) and ignore programmatic updates
(``event.client is None``), so that writing a snapshot's value into a widget never sends a
command back.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal

import numpy as np
import viser

from app.engine import commands as c
from app.engine.changes import TP_KERNELS, GainsChange, RobotChange, TPChange, WallChange
from app.engine.presets import PRESETS
from app.engine.snapshot import Snapshot
from app.settings import Settings
from app.viewer.actions import Actions
from app.viewer.collision import CollisionTest
from cmp.arm import ArmParams
from cmp.contact import Wall
from cmp.controller import Gains
from cmp.params import bounds_of
from cmp.robots import ROBOTS, available
from cmp.torque_primitive import LEARNING_ERRORS, TPParams

GAIN_SLIDERS: dict[str, tuple[str, type, float]] = {  # name: (label, its parameter dataclass, step)
    "kp": ("Kp [N/m]", Gains, 5.0),
    "kd": ("Kd [N s/m]", Gains, 1.0),
    "ki": ("Ki [N s²/m]", Gains, 0.5),
    "kn": ("Kn [N m s/rad]", Gains, 0.1),
    "kq": ("Kq [N m/rad]", Gains, 1.0),
    "initial_gain": ("Learning gain", TPParams, 0.05),
    "alpha_t": ("α_t (Eq. 10 error)", TPParams, 1.0),
    "beta_t": ("β_t (Eq. 10 error)", TPParams, 0.5),
}


START_LOOK: dict[
    str, tuple[str, Literal["green", "gray", "red"], bool]
] = {  # status -> the Start button's (label, color, disabled): it shows what learning does
    "idle": ("Start", "green", False),
    "learning": ("Running…", "gray", True),
    "paused": ("Resume", "green", False),
    "diverged": ("Diverged: Start again", "red", False),
    "error": ("Error: Start again", "red", False),
}


def robot_choices(current: str) -> tuple[str, ...]:
    """The robot dropdown's options: the shipped robots that can load here, and the present one
    (a user's URDF, or a shipped one without its package)."""
    names = tuple(name for name in ROBOTS if available(name))
    return names if current in names else (*names, current)


def add_slider(gui: viser.GuiApi, label: str, lo: float, hi: float, step: float, value: float) -> viser.GuiSliderHandle:
    """A slider over [lo, hi] showing ``value`` clipped to it, as :meth:`Panels.follow` shows it
    later (viser refuses an initial value outside the range: ``--speed 50`` is valid, the slider
    ends at 16)."""
    return gui.add_slider(label, lo, hi, step, type(value)(min(max(value, lo), hi)))


def slider_range(cls: type, name: str) -> tuple[float, float]:
    """A slider's (min, max): the working range that the parameter's dataclass declares."""
    return bounds_of(cls, name).slider_range


def _set_gain(name: str, cls: type) -> Callable[[Any], c.Command]:
    """The command that sets one gain (or TP learning rate) from a slider value."""
    if cls is TPParams:
        return lambda v: c.Configure(tp=TPChange.of({name: float(v)}))
    return lambda v: c.Configure(gains=GainsChange.of({name: float(v)}))


def _value(s: Snapshot, name: str) -> float:
    """A gain's value in the snapshot: Eq. (8)'s in ``s.gains``, the TP's rates in ``s.tp``."""
    return getattr(s.tp if GAIN_SLIDERS[name][1] is TPParams else s.gains, name)


class Panels:
    """Folders: learning, gains, robot, wall, teach, presets (plots live in :mod:`app.viewer.plots`)."""

    def __init__(
        self,
        server: viser.ViserServer,
        actions: Actions,
        after_learning: Callable[[], None] | None = None,
    ):
        gui = server.gui
        self.actions = a = actions
        s = actions.engine.snapshot()
        self.status = gui.add_markdown(self._status_text(s))
        self.robot = gui.add_dropdown(
            "Robot model", robot_choices(s.robot.model), initial_value=s.robot.model, hint="switching stops learning"
        )
        self.robot.on_update(a.on_change(lambda v: c.Configure(robot=RobotChange(model=str(v)))))
        with gui.add_folder("Learning"):
            self.start = gui.add_button("Start", color="green", icon=viser.Icon.PLAYER_PLAY)
            self.start.on_click(a.sends(c.Start))
            gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE).on_click(a.sends(c.Pause))
            gui.add_button("Step", icon=viser.Icon.PLAYER_TRACK_NEXT).on_click(a.sends(c.Step))
            gui.add_button("Reset TP", color="gray").on_click(a.sends(lambda: c.Reset("tp")))
            gui.add_button("Reset all", color="red", hint="back to the preset; the gains are kept").on_click(
                a.sends(lambda: c.Reset("all"))
            )
            self.pace = gui.add_dropdown("Pace", ("live", "fast"), initial_value=s.pace)
            self.pace.on_update(a.on_change(lambda v: c.Configure(pace=str(v))))
            self.speed = add_slider(gui, "Speed ×", *slider_range(Settings, "speed"), 0.25, float(s.speed))
            self.speed.on_update(a.on_change(lambda v: c.Configure(speed=float(v))))
        if after_learning is not None:
            after_learning()
        with gui.add_folder("Gains", expand_by_default=False):
            self.gains: dict[str, viser.GuiSliderHandle[float]] = {}
            for name, (label, cls, step) in GAIN_SLIDERS.items():
                h = add_slider(gui, label, *slider_range(cls, name), step, float(_value(s, name)))
                h.on_update(a.on_change(_set_gain(name, cls)))
                self.gains[name] = h
            self.error = gui.add_dropdown("Learning error", LEARNING_ERRORS, initial_value=s.tp.learning_error)
            self.error.on_update(a.on_change(lambda v: c.Configure(tp=TPChange(learning_error=str(v)))))
            lo, hi = TP_KERNELS.slider_range
            self.kernels = add_slider(gui, "TP kernels", int(lo), int(hi), 1, int(s.tp.n_kernels))
            self.kernels.on_update(a.on_change(lambda v: c.Configure(tp=TPChange(n_kernels=int(v)))))
        with gui.add_folder("Robot", expand_by_default=False):
            inertia = slider_range(ArmParams, "inertia_scale")
            self.inertia = add_slider(gui, "Inertia ×", *inertia, 0.1, float(s.robot.inertia_scale))
            self.inertia.on_update(a.on_change(lambda v: c.Configure(robot=RobotChange(inertia_scale=float(v)))))
            mass = slider_range(ArmParams, "mass_scale")
            self.mass = add_slider(gui, "Mass ×", *mass, 0.1, float(s.robot.mass_scale))
            self.mass.on_update(a.on_change(lambda v: c.Configure(robot=RobotChange(mass_scale=float(v)))))
            self.gravity = gui.add_checkbox("Gravity", s.robot.gravity)
            self.gravity.on_update(a.on_change(lambda v: c.Configure(robot=RobotChange(gravity=bool(v)))))
            gui.add_button("Bump inertia ×5", icon=viser.Icon.BOLT).on_click(a.sends(c.BumpInertia))
        with gui.add_folder("Wall", expand_by_default=False):
            self.wall = gui.add_checkbox("Wall", s.wall.enabled, hint="drop an unforeseen wall on the path")
            self.wall.on_update(a.on_change(lambda v: c.Configure(wall=WallChange(enabled=bool(v)))))
            # A point of the task space: 2 numbers on the planar arm, 3 on a 3-D one (the other hidden).
            planar = len(s.wall.point) == 2
            point = np.asarray(s.wall.point, float)
            point2 = point[:2] if planar else np.ones(2)
            point3 = np.zeros(3) if planar else point
            self.wall_point2 = gui.add_vector2("Wall point [m]", point2, step=0.05, visible=planar)
            self.wall_point3 = gui.add_vector3("Wall point [m]", point3, step=0.02, visible=not planar)
            set_point = a.on_change(lambda v: c.Configure(wall=WallChange(point=tuple(v))))
            self.wall_point2.on_update(set_point)
            self.wall_point3.on_update(set_point)
            lo, hi = slider_range(Wall, "stiffness")  # [N/m], shown in kN/m
            self.stiffness = add_slider(gui, "Stiffness [kN/m]", lo / 1e3, hi / 1e3, 1.0, s.wall.stiffness / 1e3)
            self.stiffness.on_update(a.on_change(lambda v: c.Configure(wall=WallChange(stiffness=float(v) * 1e3))))
            self.collision = CollisionTest(server, actions)
        with gui.add_folder("Teach", expand_by_default=False):
            self.record = gui.add_checkbox(
                "Record demonstration", False, hint="then drag the purple handle along a path; release to learn it"
            )
            self.teach_info = gui.add_markdown(
                "Tick *Record*, drag the purple ball, release: the path becomes the active target's DMP."
            )
            gui.add_button(
                "Undo demonstration", icon=viser.Icon.ARROW_BACK_UP, hint="the active path from before the last one"
            ).on_click(a.on_click(self._undo))
        with gui.add_folder("Presets", expand_by_default=False):
            self.preset = gui.add_dropdown("Preset", tuple(PRESETS), initial_value=s.preset)
            self.preset_info = gui.add_markdown(PRESETS[s.preset].description)
            self.preset.on_update(a.on_local(self.preset, self._describe_preset))
            gui.add_button("Load preset").on_click(a.sends(lambda: c.ApplyPreset(self.preset.value)))

    @property
    def wall_point(self) -> viser.GuiInputHandle[Any]:
        """The wall point's input of the present task dimension."""
        return self.wall_point2 if self.wall_point2.visible else self.wall_point3

    def _undo(self) -> None:
        reply = self.actions.send(c.UndoDemonstration())
        if reply is not None:
            reply.add_done_callback(self._undone)

    def _undone(self, reply) -> None:  # on the engine thread; a refusal is notified by Actions
        if reply.exception() is None:
            text = f"Undone: target {reply.result()} has its path from before the last demonstration back."
            self.actions.loop.post(setattr, self.teach_info, "content", text)

    def _describe_preset(self, event: viser.GuiEvent) -> None:
        self.preset_info.content = PRESETS[self.preset.value].description

    # --- following the snapshot -----------------------------------------------------------------
    @staticmethod
    def _status_text(s: Snapshot) -> str:
        err = "—" if s.last_rms_error_m is None else f"{s.last_rms_error_m * 1e3:.2f} mm"
        text = f"**Iteration {s.iteration}** · {s.status} · {s.pace} · RMS error {err}"
        if s.error:
            text += f"\n\n⚠️ {s.error}"
        elif s.notice:
            text += f"\n\n{s.notice}"
        return text

    def follow(self, s: Snapshot) -> None:
        """Write the snapshot's values into the widgets that differ (no commands are sent back)."""
        text = self._status_text(s)
        if self.status.content != text:
            self.status.content = text
        label, color, disabled = START_LOOK.get(s.status, START_LOOK["idle"])
        if (self.start.label, self.start.color, self.start.disabled) != (label, color, disabled):
            self.start.label, self.start.color, self.start.disabled = label, color, disabled
        if s.robot.model not in self.robot.options:  # a user's URDF
            self.robot.options = robot_choices(s.robot.model)
        planar = len(s.wall.point) == 2
        if self.wall_point2.visible != planar:
            self.wall_point2.visible, self.wall_point3.visible = planar, not planar
        pairs: list[tuple[viser.GuiInputHandle[Any], Any]] = [
            (self.pace, s.pace),
            (self.speed, float(s.speed)),
            (self.kernels, int(s.tp.n_kernels)),
            (self.error, s.tp.learning_error),
            (self.inertia, round(float(s.robot.inertia_scale), 3)),
            (self.mass, float(s.robot.mass_scale)),
            (self.gravity, s.robot.gravity),
            (self.wall, s.wall.enabled),
            (self.robot, s.robot.model),
            (self.wall_point, tuple(round(x, 3) for x in s.wall.point)),
            (self.stiffness, s.wall.stiffness / 1e3),
        ]
        pairs += [(h, float(_value(s, name))) for name, h in self.gains.items()]
        for handle, value in pairs:
            if isinstance(handle, viser.GuiSliderHandle):
                value = type(value)(min(max(value, handle.min), handle.max))  # shown clipped to the slider
            current = handle.value
            if isinstance(value, float) and not isinstance(current, bool):
                try:
                    same = abs(float(current) - value) < 1e-9 * max(1.0, abs(value))
                except TypeError:
                    same = False
            else:
                same = current == value
            if not same:
                # viser 1.1.1 defines value's setter apart from its getter, so mypy sees it read-only.
                handle.value = value  # type: ignore[misc]
