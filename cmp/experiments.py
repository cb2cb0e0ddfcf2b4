"""The experiments of Sec. 3 of [Petric2014]_ as plain functions returning plain results.

- :func:`run_reaching`: 8 targets on a 1 m circle around y0 = [1, 1.5] m, reach and return as
  one period of the periodic DMP; learning from zero TPs; a change of the arm's dynamics at
  one iteration (inertia x5 at iteration 26 in the paper) and re-adaptation (Figs. 1-3 left).
- the unforeseen wall (Fig. 3 right) is :mod:`cmp.wall_test`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from cmp.arm import ArmParams
from cmp.controller import Gains
from cmp.errors import ParameterError
from cmp.execution import Execution
from cmp.ideal_torques import feedback_share, ideal_path_torques, ideal_torques, relative_rms
from cmp.joint_path import posture_return
from cmp.learning import CMPParams, CompliantMovementPrimitive, iterate_batch
from cmp.periodic_dmp import DMPParams, PeriodicDMP
from cmp.regression import RegressionParams
from cmp.robot import Robot
from cmp.robots import ROBOTS, RobotParams, arm_defaults, make_robot
from cmp.torque_primitive import EQ10_LEAD, TPParams
from cmp.trajectory import reach_and_return

Progress = Callable[[int, int], None]

PAPER_LAW = CMPParams(
    gains=Gains(kn=0.5, kq=0.0),
    tp=TPParams(
        regression=RegressionParams(lam=0.995),
        learning_error="eq10",
        initial_gain=1.0,
        lead=0.0,
        adaptive_lead=False,
        adaptive_gain=False,
        learning_bandwidth=None,
        leakage=0.0,
        learn_null_space=False,
    ),
    posture=None,
)
"""The paper's literal law: Eq. (8) with null-space damping only (no joint path), Eq. (10) on the
task error alone, no lead, a fixed learning gain of 1, no Q-filter, the DMP's lambda = 0.995."""

EQ10_LAW = CMPParams(tp=TPParams(learning_error="eq10", initial_gain=1.0, lead=EQ10_LEAD))
"""Eq. (10)'s error with every other departure of the default (posture, null-space learning,
adaptive gain and lead, Q-filter): the previous default law, kept for comparison."""

LAWS = {"cmp-lab": CMPParams(), "eq10": EQ10_LAW, "paper": PAPER_LAW}
"""The learning laws ``cmp-lab reproduce --law`` offers: ours (the defaults), ours with Eq. (10)'s
error, and the paper's."""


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


@dataclass(frozen=True, eq=False)
class ReachingResult:
    """Per-iteration tracking errors of every target and what the figures need.

    rms_error, max_error: [m], shape (iterations, n_targets); inf for an execution that
    diverged (its error is unbounded). diverged: reasons or None,
    per iteration and target. first, pre_bump, last: one Execution per target at iteration
    1, at the iteration before the change of dynamics, and the last. tp_history: TP of the
    detail target along its period at every iteration [N m], (iterations, K, n).
    ideal: inverse dynamics of the desired motion, RNEA(q_d, q_d', q_d'') along the joint path
    that realises y_d (:func:`cmp.ideal_torques.ideal_path_torques`), per target (K, n), on the
    pre-bump arm. tp_vs_id: the pre-bump TP against it, relative RMS per target.
    tp_vs_rnea: the TP against RNEA of the executed motion, which equals the applied torque, so
    it is only the feedback share (kept for comparison). feedback: ||tau - tau_f|| / ||tau||
    per target. posture: ||q(T) - q(0)||_inf per target [rad]. tp_weights_pre_bump: TP weights
    per target before the change. clipped: per iteration and target, the control steps at which
    an applied torque was clipped to the URDF's effort limit. limit_margin: the closest any
    executed joint came to its position limits over the whole run [rad] (negative: beyond).
    """

    targets: np.ndarray
    rms_error: np.ndarray
    max_error: np.ndarray
    diverged: list[list[str | None]]
    bump_at: int | None
    first: list[Execution]
    pre_bump: list[Execution]
    last: list[Execution]
    tp_history: np.ndarray
    ideal: list[np.ndarray]
    tp_vs_id: np.ndarray
    tp_vs_rnea: np.ndarray
    feedback: np.ndarray
    posture: np.ndarray
    tp_weights_pre_bump: list[np.ndarray]
    detail_target: int
    clipped: np.ndarray | None = None  # control steps with a torque clipped to its limit, (iterations, n_targets)
    limit_margin: float = float("inf")  # [rad] the smallest distance of any executed q to its joint limits

    @property
    def mean_rms(self) -> np.ndarray:
        return self.rms_error.mean(axis=1)

    @property
    def worst_rms(self) -> np.ndarray:
        """The worst target's RMS error at every iteration [m]."""
        return self.rms_error.max(axis=1)

    def iterations_to(self, level: float) -> int | None:
        """First iteration (1-based) whose mean RMS error is at or below level [m]."""
        hit = np.flatnonzero(self.mean_rms <= level)
        return int(hit[0]) + 1 if hit.size else None

    def readapt_iterations(self, factor: float = 1.0) -> int | None:
        """Iterations after the change until the mean is back at or below factor x the
        pre-bump level (1 at the bump iteration itself; None if not within the run)."""
        if self.bump_at is None or self.bump_at > len(self.mean_rms):
            return None
        level = factor * self.mean_rms[self.bump_at - 2]
        if not np.isfinite(level):  # a target diverged before the change: no level to be back at
            return None
        after = np.flatnonzero(self.mean_rms[self.bump_at - 1 :] <= level * (1 + 1e-9))
        return int(after[0]) + 1 if after.size else None


def run_reaching(
    scenario: ReachingScenario | None = None,
    iterations: int = 40,
    bump_at: int | None = 26,
    bump_inertia: float = 5.0,
    bump_mass: float = 1.0,
    bump_payload_kg: float = 0.0,
    detail_target: int = 0,
    progress: Progress | None = None,
    batched: bool = True,
) -> ReachingResult:
    """Learn every target's CMP over ``iterations`` iterations from zero TPs.

    ``batched`` simulates all targets of an iteration in one batch (one ABA call per physics
    step for all); False runs them one at a time. Both give the same numbers.

    From iteration ``bump_at`` on (1-based; None for no change) the arm's rotational inertia is
    multiplied by ``bump_inertia`` and its masses by ``bump_mass``, a payload of
    ``bump_payload_kg`` is added at the hand, and learning continues.
    """
    sc = scenario or ReachingScenario()
    if iterations < 1:
        raise ParameterError("iterations must be at least 1")
    if bump_at is not None and bump_at < 2:
        raise ParameterError(f"bump_at must be >= 2 (an iteration before the change sets the level), got {bump_at}")
    arm = sc.make_robot()
    bumped = (
        arm.with_params(
            inertia_scale=sc.arm.inertia_scale * bump_inertia,
            mass_scale=sc.arm.mass_scale * bump_mass,
            payload_kg=sc.arm.payload_kg + bump_payload_kg,
        )
        if bump_at
        else arm
    )
    q0 = sc.initial_configuration(arm)
    targets = sc.targets()
    T = len(targets)
    rms, mx = np.full((iterations, T), np.nan), np.full((iterations, T), np.nan)
    diverged: list[list[str | None]] = [[None] * T for _ in range(iterations)]
    primitives = [sc.primitive(t, arm.n) for t in targets]
    tp_hist = np.zeros((iterations,) + primitives[detail_target].feedforward().shape)
    pre_iter = (bump_at - 1) if bump_at and bump_at <= iterations else iterations
    first: list[Execution] = []
    pre: list[Execution] = []
    ideal: list[np.ndarray] = []
    weights: list[np.ndarray] = []
    tp_vs_id, tp_vs, feedback, posture = np.zeros(T), np.zeros(T), np.zeros(T), np.zeros(T)
    clipped = np.zeros((iterations, T), int)
    margin = float("inf")
    for i in range(iterations):
        robot = bumped if bump_at and i + 1 >= bump_at else arm
        tp_hist[i] = primitives[detail_target].feedforward()
        if batched:
            executions = iterate_batch(primitives, robot, q0)
        else:
            executions = [c.iterate(robot, q0) for c in primitives]
        for j, ex in enumerate(executions):
            # a diverged execution's error is unbounded: its RMS over the steps before it stopped
            # would read as tracking (a few steps near the start are micrometres)
            gone = ex.diverged is not None
            rms[i, j], mx[i, j] = (np.inf, np.inf) if gone else (ex.rms_error, ex.max_error)
            diverged[i][j] = ex.diverged
            clipped[i, j] = ex.clipped
            if len(ex.q):
                margin = min(margin, float(np.min([ex.q - robot.position_lower, robot.position_upper - ex.q])))
        if i == 0:
            first = executions
        if i + 1 == pre_iter:
            pre = executions
            ideal = [ideal_path_torques(robot, _path(c, robot, q0, sc)) for c in primitives]
            whole = [ex.diverged is None for ex in executions]  # a cut-short execution has no figure
            tp_vs_id = np.array(
                [relative_rms(ex.tau_f, tau) if ok else np.nan for ex, tau, ok in zip(executions, ideal, whole)]
            )
            tp_vs = np.array(
                [
                    relative_rms(ex.tau_f, ideal_torques(robot, ex)) if ok else np.nan
                    for ex, ok in zip(executions, whole)
                ]
            )
            feedback = np.array([feedback_share(ex) if ok else np.nan for ex, ok in zip(executions, whole)])
            posture = np.array([posture_return(ex.q, ex.q_end) if ok else np.nan for ex, ok in zip(executions, whole)])
            weights = [c.tp.w.copy() for c in primitives]
        if progress:
            progress((i + 1) * T, iterations * T)
    last = executions
    return ReachingResult(
        targets,
        rms,
        mx,
        diverged,
        bump_at if bump_at and bump_at <= iterations else None,
        first,
        pre,
        last,
        tp_hist,
        ideal,
        tp_vs_id,
        tp_vs,
        feedback,
        posture,
        weights,
        detail_target,
        clipped,
        margin,
    )


def _path(c: CompliantMovementPrimitive, arm: Robot, q0: np.ndarray, sc: ReachingScenario):
    """The joint path the ideal torques follow: the CMP's own, or, under a law without one (the
    paper's), the one the default posture would resolve (the same definition for both laws)."""
    path = c.joint_path(arm, q0)
    if path is None:
        path = CompliantMovementPrimitive(c.dmp, arm.n, CMPParams(sim=sc.cmp.sim)).joint_path(arm, q0)
    assert path is not None
    return path


__all__ = [
    "EQ10_LAW",
    "LAWS",
    "PAPER_LAW",
    "ReachingScenario",
    "ReachingResult",
    "run_reaching",
]
