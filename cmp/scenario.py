"""The paper's reaching task (Sec. 3) as a value: :class:`ReachingScenario`, on the planar arm or
on any robot of :mod:`cmp.robots` (:meth:`ReachingScenario.on`), and how a robot without a preset
gets its start (:func:`manipulable_posture`). :mod:`cmp.experiments` runs it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cmp.arm import ArmParams
from cmp.errors import ParameterError
from cmp.learning import CMPParams, CompliantMovementPrimitive
from cmp.periodic_dmp import DMPParams, PeriodicDMP
from cmp.robot import Robot
from cmp.robots import ROBOTS, RobotParams, arm_defaults, make_robot
from cmp.trajectory import reach_and_return

URDF_RADIUS = 0.1
"""[m], the circle of targets of a user's URDF (which has no preset): around its hand at its most
manipulable posture (:func:`manipulable_posture`)."""
URDF_PLANE = ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
"""Its plane: y (sideways) and z (up), as the shipped 3-D robots'."""


@dataclass(frozen=True)
class ReachingScenario:
    """The paper's reaching task (Sec. 3); every field can be varied. :meth:`on` gives it on
    another robot (:mod:`cmp.robots`), with that robot's start, circle and posture."""

    y0: tuple[float, ...] = (1.0, 1.5)  # [m], initial end-effector position (2 or 3 numbers)
    radius: float = 1.0  # [m], targets on a circle of this radius around y0
    n_targets: int = 8  # [-]
    angle_offset_deg: float = 0.0  # [deg], angle of the first target (0: to the right)
    period: float = 2.0  # [s], reach (half the period) and return
    q0_seed: tuple[float, ...] = (2.4, -1.7, -0.5)  # [rad], seed of the IK for the initial posture
    arm: ArmParams = field(default_factory=ArmParams)  # the dynamics conditions (and the planar geometry)
    dmp: DMPParams = field(default_factory=DMPParams)
    cmp: CMPParams = field(default_factory=CMPParams)
    robot: RobotParams = field(default_factory=RobotParams)
    # two orthonormal task-space axes the circle spans (angle 0 along the first); None: x and y
    plane: tuple[tuple[float, ...], tuple[float, ...]] | None = None

    @classmethod
    def on(cls, robot: str | RobotParams, **changes) -> ReachingScenario:
        """The paper's task on a robot: its preset's start y0, circle (radius, plane), IK seed and
        dynamics conditions (3-D robots in gravity, compensated), then ``changes``."""
        robot = robot if isinstance(robot, RobotParams) else RobotParams(robot)
        preset = ROBOTS.get(robot.model)
        base: dict = {"robot": robot, "arm": arm_defaults(robot)}
        if preset is not None and not robot.is_planar:
            base.update(y0=preset.y0, radius=preset.radius, plane=preset.plane, q0_seed=preset.ready)
        elif preset is None:  # a user's URDF: its hand at its most manipulable posture
            arm = make_robot(robot, base["arm"])
            seed = manipulable_posture(arm)
            y0 = tuple(float(x) for x in arm.forward_kinematics(seed))
            base.update(y0=y0, radius=URDF_RADIUS, plane=URDF_PLANE, q0_seed=tuple(map(float, seed)))
        return cls(**{**base, **changes})

    def __post_init__(self) -> None:
        if not (np.isfinite(self.radius) and 0.0 < self.radius):
            raise ParameterError(f"radius must be positive, got {self.radius!r}")
        if not 1 <= self.n_targets <= 64:
            raise ParameterError(f"n_targets must be in [1, 64], got {self.n_targets!r}")
        if not (np.isfinite(self.period) and 0.2 <= self.period <= 60.0):
            raise ParameterError(f"period must be in [0.2, 60] s, got {self.period!r}")
        if not all(np.isfinite(x) for x in self.y0):
            raise ParameterError(f"y0 must be finite, got {self.y0!r}")
        u, v = self.axes
        if not (len(u) == len(v) == len(self.y0) and abs(np.dot(u, v)) < 1e-9 and np.allclose([u @ u, v @ v], 1.0)):
            raise ParameterError(f"plane must be two orthonormal {len(self.y0)}-vectors, got {self.plane!r}")
        if not self.robot.is_planar:
            return  # a 3-D robot's reach is checked by its inverse kinematics and joint paths
        if len(self.q0_seed) != self.arm.n_links:
            object.__setattr__(self, "q0_seed", default_seed(self.arm.n_links))
        reach = self.arm.reach
        for t in self.targets():
            if np.linalg.norm(t) >= 0.98 * reach:
                raise ParameterError(f"target {np.round(t, 3).tolist()} is out of the arm's reach ({reach} m)")

    @property
    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        """The circle's two in-plane unit axes."""
        if self.plane is None:
            d = len(self.y0)
            return np.eye(d)[0], np.eye(d)[1]
        return np.asarray(self.plane[0], float), np.asarray(self.plane[1], float)

    def make_robot(self) -> Robot:
        """The robot this scenario runs on, under its dynamics conditions."""
        return make_robot(self.robot, self.arm)

    def targets(self) -> np.ndarray:
        """Target positions [m], shape (n_targets, d), counter-clockwise from the offset angle in
        the plane of :attr:`axes`."""
        ang = np.deg2rad(self.angle_offset_deg) + 2 * np.pi * np.arange(self.n_targets) / self.n_targets
        if self.plane is None and len(self.y0) == 2:  # the planar arm's, as they always were
            return np.asarray(self.y0) + self.radius * np.stack([np.cos(ang), np.sin(ang)], axis=1)
        u, v = self.axes
        return np.asarray(self.y0) + self.radius * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v)

    def initial_configuration(self, arm: Robot) -> np.ndarray:
        """Joint angles q0 at y0 (the same for every target and iteration), inside the joint limits."""
        seed = self.q0_seed if len(self.q0_seed) == arm.n else np.clip(0.0, arm.position_lower, arm.position_upper)
        return arm.posture_at(self.y0, seed)

    def primitive(self, target: np.ndarray, n_joints: int) -> CompliantMovementPrimitive:
        """A fresh CMP (zero TP) whose DMP is learned from a reach-and-return demonstration."""
        demo = reach_and_return(self.y0, target, self.period, self.cmp.sim.dt)
        return CompliantMovementPrimitive(PeriodicDMP.fit(demo, self.dmp), n_joints, self.cmp)


def manipulable_posture(arm: Robot, samples: int = 512) -> np.ndarray:
    """The start of a robot that has no preset: of ``samples`` postures drawn (with a fixed seed)
    in the middle half of every joint's range (+-pi/2 where it has none), and the posture nearest
    zero, the one of greatest manipulability sqrt(det(J J^T)) (Yoshikawa's measure): far from the
    singularities and the joint limits, where a circle of targets around the hand is reachable.
    A URDF's zero is often the arm stretched out, near a singularity (the xArm 7's has a fifth of
    the manipulability of the posture chosen)."""
    lo = np.where(np.isfinite(arm.position_lower), arm.position_lower, -np.pi)
    hi = np.where(np.isfinite(arm.position_upper), arm.position_upper, np.pi)
    mid, half = (lo + hi) / 2, (hi - lo) / 4
    rng = np.random.default_rng(0)
    candidates = np.vstack([np.clip(0.0, lo, hi), mid + half * rng.uniform(-1.0, 1.0, size=(samples, arm.n))])

    def manipulability(q: np.ndarray) -> float:
        J = arm.jacobian(q)
        return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))

    return candidates[int(np.argmax([manipulability(q) for q in candidates]))]


def default_seed(n_links: int) -> tuple[float, ...]:
    """An elbow-up IK seed for any number of links."""
    return (2.4,) + (-(np.pi - 0.4) / (n_links - 1),) * (n_links - 1)


__all__ = ["URDF_PLANE", "URDF_RADIUS", "ReachingScenario", "default_seed", "manipulable_posture"]
