"""Immutable snapshots of the lab, published by the engine and read by routes and the viewer.

The engine builds a new :class:`Snapshot` after every change and swaps one reference under a
lock; readers never see a half-updated lab. Arrays are read-only (the library's executions
already are; everything else goes through :func:`frozen`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import Any, Literal, get_args

import numpy as np

# The history's types live with the history (app.engine.history); readers may name them from here too.
from app.engine.history import HistoryEntry as HistoryEntry
from app.engine.history import HistoryView
from app.engine.history import TargetResult as TargetResult
from cmp.execution import Execution
from cmp.robot import Drawing


def frozen(a) -> np.ndarray:
    """A read-only float copy of an array."""
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class GainsState:
    kp: float  # [N/m], Eq. (8)
    kd: float  # [N s/m], Eq. (8)
    ki: float  # [N s^2/m], Eq. (8)
    kn: float  # [N m s/rad], Eq. (8), null-space damping
    kq: float  # [N m/rad], null-space stiffness towards the joint path (departure)


@dataclass(frozen=True)
class TPState:
    learning_error: str  # "inverse" or "eq10", what the TP learns from
    initial_gain: float  # [-], the learning gain the user set (it adapts from there)
    alpha_t: float  # [1/s^2], Eq. (10)
    beta_t: float  # [1/s], Eq. (10)
    n_kernels: int  # kernels of each TP, Eq. (9)


@dataclass(frozen=True)
class RobotState:
    """Which robot (``model``: a name of ``GET /api/robots`` or a URDF path) and its dynamics conditions."""

    inertia_scale: float  # [-]
    mass_scale: float  # [-]
    gravity: bool
    model: str = "planar3"
    ee_frame: str = "ee"  # the end-effector frame
    package_dir: str | None = None  # a URDF's package:// root, as given (None: the shipped robots')
    payload_kg: float = 0.0  # [kg] at the hand
    gravity_compensation: bool = False  # the controller adds g(q) of the nominal model
    joints: int = 3  # [-], n: joints kept for reaching (the Panda's fingers are locked)
    task_dim: int = 2  # [-], d: targets, paths, the wall's point and normal have d numbers
    joint_names: tuple[str, ...] = ()  # in configuration order (the columns of q, tau)


@dataclass(frozen=True)
class WallState:
    enabled: bool
    point: tuple[float, ...]  # [m], 2 or 3 numbers (the task dimension)
    normal: tuple[float, ...]  # [-], unit, towards the free side
    stiffness: float  # [N/m]
    damping: float  # [N s/m]


@dataclass(frozen=True, eq=False)
class Playback:
    """The latest execution to draw: joint points at each step and when it started to play.

    points: [m] (K, len(tips) + 1, d). started_at: time.monotonic() at which step 0 was shown, or None
    (fast pace: the viewer loops it). speed: real-time factor.
    """

    target: int
    iteration: int
    execution: Execution
    points: np.ndarray
    started_at: float | None
    speed: float

    def at_speed(self, speed: float, now: float) -> Playback:
        """This playback re-timed to ``speed`` from the step it has reached at ``now`` (monotonic)."""
        if self.started_at is None or speed == self.speed:
            return self
        played = (now - self.started_at) * self.speed  # [s] of the execution shown so far
        return replace(self, started_at=now - played / speed, speed=speed)


@dataclass(frozen=True, eq=False)
class TorqueCurves:
    """TP of the active target along its period [N m] (K, n): now, in the last execution, RNEA,
    and for a target whose CMP was predicted the prediction's mean and std (else None)."""

    t: np.ndarray
    current: np.ndarray
    previous: np.ndarray | None
    ideal: np.ndarray | None
    predicted: np.ndarray | None = None
    predicted_std: np.ndarray | None = None


EventKind = Literal["inertia bump", "wall on", "wall off", "demonstration", "reset"]
EVENT_KINDS: tuple[EventKind, ...] = get_args(EventKind)


@dataclass(frozen=True)
class LabEvent:
    """A change that alters what learning faces, and when: ``iteration`` iterations were complete
    when it happened, so iteration ``iteration + 1`` is the first that meets it (the error plot
    marks it between the two)."""

    iteration: int  # [-], completed iterations at the change
    kind: EventKind


@dataclass(frozen=True, eq=False)
class Snapshot:
    """Everything a reader may see of the lab at one instant."""

    version: int
    status: str  # "idle" | "learning" | "paused" | "error"
    iteration: int  # completed iterations
    pace: str  # "live" | "fast"
    speed: float
    targets: tuple[tuple[float, ...], ...]  # [m], each robot.task_dim numbers
    active_target: int
    gains: GainsState
    tp: TPState
    robot: RobotState
    wall: WallState
    last_rms_error_m: float | None
    error: str | None
    notice: str | None
    preset: str
    y0: tuple[float, ...]  # [m], robot.task_dim numbers
    reach: float  # [m], from the origin (a 3-D robot's: an upper bound, its links stretched)
    history: HistoryView  # every iteration's summary, the recent ones' details (app.engine.history)
    desired: tuple[np.ndarray, ...]  # per target, the DMP's path [m] (K, d)
    previous_paths: tuple[np.ndarray, ...]  # active target's earlier actual paths, oldest first
    rest_points: np.ndarray  # arm points at the active target's q0 [m] (len(tips) + 1, d)
    playback: Playback | None
    torques: TorqueCurves | None
    demonstration: np.ndarray | None  # the taught path [m] (K, d) of the active target
    archive: MappingProxyType  # iteration -> tuple[Execution, ...] (one per target)
    restored_iteration: int = 0  # iterations 1..this came from a state file: history only, no time series
    resets: int = 0  # [-], resets of the learning state so far (a preset load is one)
    events: tuple[LabEvent, ...] = ()  # since the last reset (which is the first, unless the lab just began)
    drawing: Drawing = Drawing()  # how the viewer draws the robot (its URDF and joints; none: the planar arm)
    rest_q: np.ndarray | None = None  # [rad] (n,), the active target's initial posture q0 (for a URDF drawing)
    generalise: bool = False  # the Generalise switch: new and dragged targets get predicted CMPs
    generalised: tuple[Any, ...] = ()  # per target, its app.engine.generalise.Generalised or None
    task: Any = None  # the app.engine.generalise.TaskKey of the lab's task (what the database compares)

    def executions(self, iteration: int) -> tuple[Execution, ...] | None:
        return self.archive.get(iteration)
