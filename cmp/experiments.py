"""The experiments of Sec. 3 of [Petric2014]_ as plain functions returning plain results.

- :func:`run_reaching`: 8 targets on a 1 m circle around y0 = [1, 1.5] m, reach and return as
  one period of the periodic DMP; learning from zero TPs; a change of the arm's dynamics at
  one iteration (inertia x5 at iteration 26 in the paper) and re-adaptation (Figs. 1-3 left).
- :func:`run_wall`: an unforeseen wall on the learned path, CMP against a high-gain feedback
  controller tuned to at least the CMP's free-space accuracy (Fig. 3 right).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike

from cmp.arm import ArmParams, PlanarArm
from cmp.contact import Wall
from cmp.controller import Gains
from cmp.errors import ParameterError
from cmp.joint_path import posture_return
from cmp.learning import (
    CMPParams,
    CompliantMovementPrimitive,
    batch_steps,
    drain,
    feedback_share,
    ideal_path_torques,
    ideal_torques,
    iterate_batch,
    relative_rms,
)
from cmp.periodic_dmp import DMPParams, PeriodicDMP
from cmp.regression import RegressionParams
from cmp.simulation import Execution, SimParams
from cmp.stability import spectral_radius
from cmp.torque_primitive import TPParams
from cmp.trajectory import reach_and_return

Progress = Callable[[int, int], None]

PAPER_LAW = CMPParams(
    gains=Gains(kn=0.5, kq=0.0),
    tp=TPParams(
        regression=RegressionParams(lam=0.995),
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
task error alone, no lead, a fixed learning gain, no Q-filter, the DMP's lambda = 0.995."""

LAWS = {"cmp-lab": CMPParams(), "paper": PAPER_LAW}
"""The learning laws ``cmp-lab reproduce --law`` offers: ours (the defaults) and the paper's."""


@dataclass(frozen=True)
class ReachingScenario:
    """The paper's reaching task (Sec. 3); every field can be varied."""

    y0: tuple[float, float] = (1.0, 1.5)  # [m], initial end-effector position
    radius: float = 1.0  # [m], targets on a circle of this radius around y0
    n_targets: int = 8  # [-]
    angle_offset_deg: float = 0.0  # [deg], angle of the first target (0: to the right)
    period: float = 2.0  # [s], reach (half the period) and return
    q0_seed: tuple[float, ...] = (2.4, -1.7, -0.5)  # [rad], seed of the IK for the initial posture
    arm: ArmParams = field(default_factory=ArmParams)
    dmp: DMPParams = field(default_factory=DMPParams)
    cmp: CMPParams = field(default_factory=CMPParams)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.radius) and 0.0 < self.radius):
            raise ParameterError(f"radius must be positive, got {self.radius!r}")
        if not 1 <= self.n_targets <= 64:
            raise ParameterError(f"n_targets must be in [1, 64], got {self.n_targets!r}")
        if not (np.isfinite(self.period) and 0.2 <= self.period <= 60.0):
            raise ParameterError(f"period must be in [0.2, 60] s, got {self.period!r}")
        if len(self.q0_seed) != self.arm.n_links:
            object.__setattr__(self, "q0_seed", default_seed(self.arm.n_links))
        reach = self.arm.reach
        for t in self.targets():
            if np.linalg.norm(t) >= 0.98 * reach:
                raise ParameterError(f"target {np.round(t, 3).tolist()} is out of the arm's reach ({reach} m)")

    def targets(self) -> np.ndarray:
        """Target positions [m], shape (n_targets, 2), counter-clockwise from the offset angle."""
        ang = np.deg2rad(self.angle_offset_deg) + 2 * np.pi * np.arange(self.n_targets) / self.n_targets
        return np.asarray(self.y0) + self.radius * np.stack([np.cos(ang), np.sin(ang)], axis=1)

    def initial_configuration(self, arm: PlanarArm) -> np.ndarray:
        """Joint angles q0 at y0 (the same for every target and iteration)."""
        return arm.inverse_kinematics(self.y0, self.q0_seed)

    def primitive(self, target: np.ndarray, n_joints: int) -> CompliantMovementPrimitive:
        """A fresh CMP (zero TP) whose DMP is learned from a reach-and-return demonstration."""
        demo = reach_and_return(self.y0, target, self.period, self.cmp.sim.dt)
        return CompliantMovementPrimitive(PeriodicDMP.fit(demo, self.dmp), n_joints, self.cmp)


def default_seed(n_links: int) -> tuple[float, ...]:
    """An elbow-up IK seed for any number of links."""
    return (2.4,) + (-(np.pi - 0.4) / (n_links - 1),) * (n_links - 1)


@dataclass(frozen=True, eq=False)
class ReachingResult:
    """Per-iteration tracking errors of every target and what the figures need.

    rms_error, max_error: [m], shape (iterations, n_targets). diverged: reasons or None,
    per iteration and target. first, pre_bump, last: one Execution per target at iteration
    1, at the iteration before the change of dynamics, and the last. tp_history: TP of the
    detail target along its period at every iteration [N m], (iterations, K, n).
    ideal: inverse dynamics of the desired motion, RNEA(q_d, q_d', q_d'') along the joint path
    that realises y_d (:func:`cmp.learning.ideal_path_torques`), per target (K, n), on the
    pre-bump arm. tp_vs_id: the pre-bump TP against it, relative RMS per target.
    tp_vs_rnea: the TP against RNEA of the executed motion, which equals the applied torque, so
    it is only the feedback share (kept for comparison). feedback: ||tau - tau_f|| / ||tau||
    per target. posture: ||q(T) - q(0)||_inf per target [rad]. tp_weights_pre_bump: TP weights
    per target before the change.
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
        after = np.flatnonzero(self.mean_rms[self.bump_at - 1 :] <= level * (1 + 1e-9))
        return int(after[0]) + 1 if after.size else None


def run_reaching(
    scenario: ReachingScenario | None = None,
    iterations: int = 40,
    bump_at: int | None = 26,
    bump_inertia: float = 5.0,
    bump_mass: float = 1.0,
    detail_target: int = 0,
    progress: Progress | None = None,
    batched: bool = True,
) -> ReachingResult:
    """Learn every target's CMP over ``iterations`` iterations from zero TPs.

    ``batched`` simulates all targets of an iteration in one batch (one ABA call per physics
    step for all); False runs them one at a time. Both give the same numbers.

    From iteration ``bump_at`` on (1-based; None for no change) the arm's rotational inertia is
    multiplied by ``bump_inertia`` and its masses by ``bump_mass``, and learning continues.
    """
    sc = scenario or ReachingScenario()
    if iterations < 1:
        raise ParameterError("iterations must be at least 1")
    if bump_at is not None and bump_at < 2:
        raise ParameterError(f"bump_at must be >= 2 (an iteration before the change sets the level), got {bump_at}")
    arm = PlanarArm(sc.arm)
    bumped = (
        arm.with_params(inertia_scale=sc.arm.inertia_scale * bump_inertia, mass_scale=sc.arm.mass_scale * bump_mass)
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
    for i in range(iterations):
        robot = bumped if bump_at and i + 1 >= bump_at else arm
        tp_hist[i] = primitives[detail_target].feedforward()
        if batched:
            executions = iterate_batch(primitives, robot, q0)
        else:
            executions = [c.iterate(robot, q0) for c in primitives]
        for j, ex in enumerate(executions):
            rms[i, j], mx[i, j], diverged[i][j] = ex.rms_error, ex.max_error, ex.diverged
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
    )


def _path(c: CompliantMovementPrimitive, arm: PlanarArm, q0: np.ndarray, sc: ReachingScenario):
    """The joint path the ideal torques follow: the CMP's own, or, under a law without one (the
    paper's), the one the default posture would resolve (the same definition for both laws)."""
    path = c.joint_path(arm, q0)
    if path is None:
        path = CompliantMovementPrimitive(c.dmp, arm.n, CMPParams(sim=sc.cmp.sim)).joint_path(arm, q0)
    assert path is not None
    return path


@dataclass(frozen=True, eq=False)
class WallResult:
    """The collision test: one wall, the CMP and the high-gain controller (Fig. 3 right).

    high_gain_gains: the baseline's gains; control_period: its control step [s] (the CMP's own
    0.01 s unless asked otherwise). accuracy_matched: whether the baseline tracks at least as
    well as the CMP in free space; when no controller that is stable with the gain margin does,
    it is the stiffest one that is, and this is False. gain_margin: the factor by which every
    baseline gain could still be multiplied with the sampled loop stable (None: not checked).
    """

    wall: Wall
    cmp: Execution
    high_gain: Execution
    cmp_free: Execution
    high_gain_free: Execution
    high_gain_gains: Gains
    control_period: float
    accuracy_matched: bool
    gain_margin: float | None

    @property
    def ratio(self) -> float:
        """Impulse of the high-gain controller over the CMP's."""
        return self.high_gain.impulse / max(self.cmp.impulse, 1e-12)


def wall_across_path(y0: ArrayLike, target: ArrayLike, fraction: float = 0.6, **kw) -> Wall:
    """A wall perpendicular to the straight reach, ``fraction`` of the way from y0 to target."""
    y0, target = np.asarray(y0, float), np.asarray(target, float)
    d = (target - y0) / np.linalg.norm(target - y0)
    return Wall(point=tuple(y0 + fraction * (target - y0)), normal=tuple(-d), **kw)


HIGH_GAIN_1KHZ = SimParams(dt=0.001, substeps=1)
"""A 1 kHz control step for the second, labelled comparison (``wall_1khz``): pure feedback stiff
enough to match the CMP's sub-millimetre tracking needs it, which favours the baseline."""

GAIN_MARGIN = 2.0
"""The baseline at the CMP's control period keeps this gain margin: all its gains x2 would still
leave the sampled loop stable (the classical 6 dB)."""


def stiffer(base: Gains, s: float) -> Gains:
    """The task-space loop's bandwidth x s at the same damping ratio (kp x s^2, kd x s); the
    null-space posture gains stay, since the baseline is to be stiff where it tracks."""
    return replace(base, kp=base.kp * s**2, kd=base.kd * s)


def _max_factor(base: Gains) -> float:
    """The largest bandwidth factor s whose gains stiffer(base, s) are still valid Gains."""
    limit = 1e7 * (1 - 1e-9)
    return float(min(np.sqrt(limit / max(base.kp, 1e-12)), limit / max(base.kd, 1e-12)))


def stable_factor(
    arm: PlanarArm, postures: np.ndarray, base: Gains, sim: SimParams, margin: float = GAIN_MARGIN
) -> float:
    """The largest s (bisection in log s) for which stiffer(base, s).times(margin) keeps the sampled
    loop stable at every posture (:func:`cmp.stability.spectral_radius` < 1)."""

    def stable(s: float) -> bool:
        return spectral_radius(arm, postures, stiffer(base, s).times(margin), sim.dt, sim.substeps) < 1.0

    lo, hi = 1e-3, _max_factor(base.times(margin))
    if stable(hi):
        return hi
    if not stable(lo):
        return lo
    for _ in range(40):
        mid = float(np.sqrt(lo * hi))
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


def tune_high_gain(
    dmp: PeriodicDMP,
    arm: PlanarArm,
    q0: np.ndarray,
    rms_goal: float,
    base: Gains,
    sim: SimParams,
    points: int = 16,
    refine_points: int = 8,
    rounds: int = 2,
    margin: float | None = GAIN_MARGIN,
) -> tuple[Gains, CompliantMovementPrimitive, bool, float | None]:
    """The softest pure-feedback gains stiffer(base, s) (task bandwidth x s) whose free-space RMS error
    is <= rms_goal, at the control step of ``sim``.

    With a ``margin``, s is bounded by :func:`stable_factor` (the sampled loop keeps that gain
    margin along the movement's joint path); if no bounded s is accurate enough, the stiffest
    bounded one is returned and marked not accuracy-matched. The search scans s on a geometric
    grid of ``points`` over [1, s_max], keeps the first accurate one, and refines between it and
    the grid point below ``rounds`` times; a diverged execution counts as not accurate. Every
    grid is one batch. Gains never leave the range Gains accepts.
    Returns (gains, a TP-less primitive on that control step, accuracy_matched, margin reached).
    """
    baseline = CompliantMovementPrimitive(dmp, arm.n, CMPParams(gains=base, sim=sim))
    path = baseline.joint_path(arm, q0)
    postures = path.q[:: max(1, len(path.q) // 20)] if path is not None else np.atleast_2d(q0)
    s_max = _max_factor(base) if margin is None else stable_factor(arm, postures, base, sim, margin)
    # never softer than the CMP's own feedback (a light arm may lack the margin even there)
    s_max = min(max(s_max, 1.0), _max_factor(base))

    def first_good(factors: np.ndarray) -> int | None:
        runs = drain(batch_steps([baseline] * len(factors), arm, q0, gains=[stiffer(base, float(f)) for f in factors]))
        good = [ex.diverged is None and ex.rms_error <= rms_goal for ex in runs]
        return good.index(True) if True in good else None

    factors = np.geomspace(1.0, s_max, points) if s_max > 1.0 else np.array([1.0])
    i = first_good(factors)
    if i is None:
        return stiffer(base, s_max), baseline, False, margin
    for _ in range(rounds if i > 0 else 0):
        lo, hi = factors[i - 1], factors[i]
        factors = np.geomspace(lo, hi, refine_points + 1)[1:]  # hi itself is known to be good
        i = first_good(factors)
        assert i is not None
        if i == 0:
            factors = np.concatenate([[lo], factors])
            i = 1
    return stiffer(base, float(factors[i])), baseline, True, margin


def run_wall(
    scenario: ReachingScenario | None = None,
    target: int = 0,
    iterations: int = 25,
    tp_weights: np.ndarray | None = None,
    fraction: float = 0.6,
    stiffness: float = 1e5,
    damping: float = 200.0,
    baseline_sim: SimParams | None = None,
) -> WallResult:
    """Learn (or load) the CMP of one target, then hit a wall with it and with high gains
    (:func:`collision_test`)."""
    sc = scenario or ReachingScenario()
    arm = PlanarArm(sc.arm)
    q0 = sc.initial_configuration(arm)
    goal = sc.targets()[target]
    cmp_ = sc.primitive(goal, arm.n)
    if tp_weights is not None:
        cmp_.tp.set_state(tp_weights, cmp_.tp.P)
    else:
        for _ in range(iterations):
            cmp_.iterate(arm, q0)
    return collision_test(cmp_, arm, q0, goal, fraction, stiffness, damping, baseline_sim)


def collision_test(
    cmp_: CompliantMovementPrimitive,
    arm: PlanarArm,
    q0: np.ndarray,
    goal: ArrayLike,
    fraction: float = 0.6,
    stiffness: float = 1e5,
    damping: float = 200.0,
    baseline_sim: SimParams | None = None,
) -> WallResult:
    """Fig. 3 (right) for a given CMP: a wall across its reach (from the DMP's start to goal),
    hit by the CMP and by high-gain feedback (the same law, Eq. 8, without TP).

    By default the baseline runs at the CMP's own control step and is the softest one that
    tracks at least as well in free space among those whose sampled loop keeps a gain margin of
    :data:`GAIN_MARGIN` (else the stiffest of those; :func:`tune_high_gain`). With
    ``baseline_sim`` (e.g. :data:`HIGH_GAIN_1KHZ`) it runs at that step, accuracy-matched, with
    no margin bound beyond valid gains.
    """
    cmp_free = cmp_.execute(arm, q0)
    sim = baseline_sim or cmp_.params.sim
    margin = GAIN_MARGIN if baseline_sim is None else None
    gains_hg, baseline, matched, reached = tune_high_gain(
        cmp_.dmp, arm, q0, cmp_free.rms_error, cmp_.params.gains, sim, margin=margin
    )
    hg_free = baseline.execute(arm, q0, gains=gains_hg, use_tp=False)
    wall = wall_across_path(cmp_.dmp.y0, goal, fraction, stiffness=stiffness, damping=damping)
    cmp_wall = cmp_.execute(arm, q0, wall=wall)
    hg_wall = baseline.execute(arm, q0, wall=wall, gains=gains_hg, use_tp=False)
    return WallResult(wall, cmp_wall, hg_wall, cmp_free, hg_free, gains_hg, sim.dt, matched, reached)


__all__ = [
    "GAIN_MARGIN",
    "HIGH_GAIN_1KHZ",
    "LAWS",
    "PAPER_LAW",
    "ReachingScenario",
    "ReachingResult",
    "WallResult",
    "collision_test",
    "run_reaching",
    "run_wall",
    "stable_factor",
    "tune_high_gain",
    "wall_across_path",
]
