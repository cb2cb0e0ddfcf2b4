"""The robot a lab runs on: which one (:class:`cmp.robots.RobotParams`), its task, and what a
target on it must satisfy.

The paper's planar arm keeps the lab's planar checks (:mod:`app.engine.workspace`). A 3-D robot
(the Panda, the UR5, a user's URDF) is checked by what it is: a target is 3 numbers, reached by
the inverse kinematics from the preset's posture along a joint path inside the joint limits
(:func:`cmp.joint_path.resolve` raises a ParameterError that names the joint).

A user's URDF has no preset of its own: its start y0 is the end effector at its most
manipulable posture (:func:`cmp.scenario.manipulable_posture`), with a circle of
:data:`cmp.scenario.URDF_RADIUS` around it in the vertical plane y-z
(:meth:`cmp.scenario.ReachingScenario.on`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.engine import presets
from cmp.arm import PlanarArm
from cmp.errors import ParameterError
from cmp.experiments import ReachingScenario
from cmp.robot import Robot
from cmp.robots import ROBOTS, ConditionedRobot, RobotParams, available, make_robot

AXES = ("x", "y", "z")


@dataclass(frozen=True)
class RobotInfo:
    """One shipped robot, as ``GET /api/robots`` lists it."""

    name: str
    title: str
    joints: int  # [-], joints kept for reaching (the Panda's fingers are locked)
    task_dim: int  # [-], 2 (the planar arm) or 3
    available: bool  # whether it loads here (the 3-D robots need example-robot-data)


def robot_list() -> tuple[RobotInfo, ...]:
    """The shipped robots: names, titles, joints (the length of each preset's ready posture)."""
    return tuple(RobotInfo(name, p.title, len(p.ready), p.task_dim, available(name)) for name, p in ROBOTS.items())


def load(preset: str, n_targets: int | None, robot: RobotParams) -> tuple[ReachingScenario, ConditionedRobot]:
    """The preset's scenario on ``robot`` and the robot under its dynamics conditions; a
    ParameterError (one line: unknown robot, URDF missing or unparsable, no such frame) if it
    cannot be loaded, and also if its start posture leaves the joint limits."""
    sc = presets.scenario(preset, n_targets, robot)  # a user's URDF: the start and circle of ReachingScenario.on
    arm = make_robot(robot, sc.arm)
    if arm.d == 3:
        sc.initial_configuration(arm)  # raises if the start leaves the joint limits
    return sc, arm


def reach_of(arm: Robot, q: np.ndarray) -> float:
    """An upper bound of the distance [m] the hand reaches from the origin: the base's distance
    plus the lengths of the segments between the contact points (the links, stretched)."""
    if isinstance(arm, PlanarArm):
        return float(arm.params.reach)  # the planar arm's own
    p = arm.points(q)
    return float(np.linalg.norm(p[0]) + np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def check_point(p, d: int, what: str, robot: str) -> np.ndarray:
    """A finite point of the robot's task space, d numbers; ParameterError that says how many."""
    p = np.asarray(p, float)
    if p.shape != (d,) or not np.all(np.isfinite(p)):
        names = ", ".join(AXES[:d])
        got = p.size if p.ndim == 1 else p.shape
        raise ParameterError(f"{what} on {robot} (task dimension {d}) must be {d} finite numbers [{names}], got {got}")
    return p
