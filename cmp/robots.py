"""The robots CMP Lab ships, and a user's own URDF: which model, which frame, which task.

- ``planar3``: the paper's planar arm (:mod:`cmp.arm`), the default.
- ``panda``: the Franka Emika Panda, 7 joints; its two finger joints are locked (closed) for
  reaching, the end effector is ``panda_hand_tcp``.
- ``ur5``: the Universal Robots UR5, 6 joints, end effector ``tool0``.

The 3-D robots' URDFs and meshes come from the ``example-robot-data`` package (the
``cmp-lab[robots]`` extra); ``package://`` paths resolve under its share directory. A user's own
URDF is ``RobotParams(model="path/to/arm.urdf", ee_frame=..., package_dir=...)``.

Each preset states the paper's experiment on that robot (Sec. 3 scaled to the arm): the start
y0 and the circle of targets around it, in the plane the axes ``plane`` span, and the posture
the inverse kinematics starts from. The 3-D circles lie in a vertical plane in front of the
robot (x forward, z up), with a radius of about a quarter of the arm's reach, well inside the
workspace and away from singularities (tests/test_robots.py holds the manipulability
sqrt(det(J J^T)) along every reach above 0.05 m^3).
"""

from __future__ import annotations

import importlib.metadata
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cmp.arm import ArmParams, PlanarArm
from cmp.errors import ParameterError
from cmp.robot import Drawing
from cmp.urdf_robot import UrdfRobot, load_urdf

PLANAR = "planar3"
DEFAULT_ARMATURE = 0.1
"""[kg m^2], the reflected rotor inertia every joint of a URDF robot gets unless told otherwise
(``RobotParams.armature``): URDFs leave the motors out, and a geared arm's wrist is then far
lighter than the real one. 0.1 is what MuJoCo Menagerie's Panda and UR5e models set. Without it
the paper's 10 ms control loop is unstable on the Panda (spectral radius 2.4 of the sampled loop),
the xArm 7 (155) and the Unitree Z1 (69); with it 0.95-0.97, and all three learn."""


@dataclass(frozen=True)
class RobotParams:
    """Which robot: a shipped one by name (:data:`ROBOTS`) or a URDF file by its path."""

    model: str = PLANAR  # a name of ROBOTS, or a path ending in .urdf
    ee_frame: str | None = None  # the end-effector frame; None: the shipped robot's (needed for a URDF path)
    package_dir: str | None = None  # where a URDF's package:// paths resolve
    armature: float | None = None  # [kg m^2] reflected rotor inertia at every joint; None: DEFAULT_ARMATURE

    def __post_init__(self) -> None:
        if not isinstance(self.model, str) or not self.model:
            raise ParameterError("robot model must be a robot's name or a URDF path")
        if self.model not in ROBOTS and not self.model.endswith(".urdf"):
            raise ParameterError(f"unknown robot {self.model!r}: one of {', '.join(ROBOTS)}, or a path to a .urdf file")
        if self.model.endswith(".urdf") and not self.ee_frame:
            raise ParameterError("a URDF robot needs its end-effector frame (ee_frame)")
        if self.armature is not None and not (np.isfinite(self.armature) and 0.0 <= self.armature <= 10.0):
            raise ParameterError(f"armature must be in [0, 10] kg m^2, got {self.armature!r}")

    @property
    def is_planar(self) -> bool:
        return self.model == PLANAR


@dataclass(frozen=True)
class RobotPreset:
    """A shipped robot and the paper's experiment on it.

    urdf: path under example-robot-data's ``robots`` directory (None: the planar arm, built in
    code). locked: joints fixed for reaching, at these positions [rad or m]. ready: the posture
    the IK of y0 starts from [rad]. y0: start and circle centre [m]; radius [m]; plane: two
    orthonormal task-space axes the circle spans (angle 0 along the first). armature: the
    reflected rotor inertia of every joint [kg m^2] (:data:`DEFAULT_ARMATURE`; the Panda's wrist,
    0.007 kg m^2 about joint 7 without it, makes the 10 ms loop unstable).
    """

    title: str
    urdf: str | None
    ee_frame: str
    ready: tuple[float, ...]
    y0: tuple[float, ...]
    radius: float
    plane: tuple[tuple[float, ...], tuple[float, ...]]
    locked: dict[str, float] = field(default_factory=dict)
    gravity: bool = True  # the 3-D robots hang in gravity, compensated by default
    gravity_compensation: bool = True
    armature: float = DEFAULT_ARMATURE

    @property
    def task_dim(self) -> int:
        return len(self.y0)


ROBOTS: dict[str, RobotPreset] = {
    PLANAR: RobotPreset(
        "planar arm, 3 links of 1 m (the paper's)",
        None,
        "ee",
        (2.4, -1.7, -0.5),
        (1.0, 1.5),
        1.0,
        ((1.0, 0.0), (0.0, 1.0)),
        gravity=False,
        gravity_compensation=False,
    ),
    "panda": RobotPreset(
        "Franka Emika Panda, 7 joints (fingers locked)",
        "panda_description/urdf/panda.urdf",
        "panda_hand_tcp",
        (0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4),
        (0.45, 0.0, 0.45),
        0.2,
        ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
        locked={"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0},
    ),
    "ur5": RobotPreset(
        "Universal Robots UR5, 6 joints",
        "ur_description/urdf/ur5_robot.urdf",
        "tool0",
        (0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0),
        (0.45, 0.1, 0.45),
        0.2,
        ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    ),
}
"""The shipped robots by name."""


ConditionedRobot = PlanarArm | UrdfRobot
"""The robots :func:`make_robot` returns: both carry their dynamics conditions (``params``,
:class:`cmp.arm.ArmParams`) and make a changed copy of themselves (``with_params``)."""


def example_robot_data() -> Path:
    """example-robot-data's share directory (where ``package://`` paths resolve), or a
    ParameterError saying how to install it."""
    try:
        share = Path(str(importlib.metadata.distribution("example-robot-data").locate_file("cmeel.prefix/share")))
    except importlib.metadata.PackageNotFoundError:
        raise ParameterError(
            "the 3-D robots need the example-robot-data package: pip install 'cmp-lab[robots]'"
        ) from None
    if not (share / "example-robot-data" / "robots").is_dir():
        raise ParameterError(f"example-robot-data is installed but has no robots under {share}")
    return share


def available(name: str) -> bool:
    """Whether a shipped robot can be loaded here (the 3-D ones need example-robot-data)."""
    if ROBOTS[name].urdf is None:
        return True
    try:
        example_robot_data()
    except ParameterError:
        return False
    return True


def preset_of(robot: RobotParams) -> RobotPreset | None:
    """The shipped robot's preset, or None for a user's URDF."""
    return ROBOTS.get(robot.model)


def arm_defaults(robot: RobotParams) -> ArmParams:
    """The dynamics conditions a robot starts with: gravity and its compensation as its preset
    says (a user's URDF: like the 3-D presets, in gravity and compensated)."""
    preset = preset_of(robot)
    if preset is None:
        return ArmParams(gravity=True, gravity_compensation=True)
    return ArmParams(gravity=preset.gravity, gravity_compensation=preset.gravity_compensation)


def make_robot(robot: RobotParams | None = None, arm: ArmParams | None = None) -> ConditionedRobot:
    """The robot ``robot`` names under the dynamics conditions ``arm`` (default: the robot's own)."""
    robot = robot or RobotParams()
    arm = arm or arm_defaults(robot)
    preset = preset_of(robot)
    if preset is not None and preset.urdf is None:
        return PlanarArm(arm)
    if preset is not None:
        assert preset.urdf is not None
        share = example_robot_data()
        path = share / "example-robot-data" / "robots" / preset.urdf
        packages: tuple[str, ...] = (str(share),)
        ee, locked, name = robot.ee_frame or preset.ee_frame, preset.locked, robot.model
    else:
        path = Path(robot.model).expanduser()
        packages = (robot.package_dir,) if robot.package_dir else (str(path.parent),)
        assert robot.ee_frame is not None
        ee, locked, name = robot.ee_frame, {}, path.name
    model = load_urdf(path, locked)
    armature = robot.armature if robot.armature is not None else (preset.armature if preset else DEFAULT_ARMATURE)
    model.armature = np.full(model.nv, armature)
    drawing = Drawing(str(path), packages, tuple(model.names[1:]), tuple(locked.items()))
    return UrdfRobot(model, ee, name, arm, drawing)


__all__ = [
    "PLANAR",
    "ROBOTS",
    "ConditionedRobot",
    "RobotParams",
    "RobotPreset",
    "arm_defaults",
    "available",
    "make_robot",
]
