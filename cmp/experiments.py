"""The experiments of Sec. 3 of [Petric2014]_ as plain functions returning plain results.

- :func:`run_reaching`: 8 targets on a 1 m circle around y0 = [1, 1.5] m, reach and return as
  one period of the periodic DMP; learning from zero TPs; a change of the arm's dynamics at
  one iteration (inertia x5 at iteration 26 in the paper) and re-adaptation (Figs. 1-3 left).
- the unforeseen wall (Fig. 3 right) is :mod:`cmp.wall_test`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from cmp.controller import Gains
from cmp.errors import ParameterError
from cmp.execution import Execution
from cmp.ideal_torques import feedback_share, ideal_path_torques, ideal_torques, relative_rms
from cmp.joint_path import posture_return
from cmp.learning import CMPParams, CompliantMovementPrimitive, LearningState, iterate_batch
from cmp.regression import RegressionParams
from cmp.robot import Robot
from cmp.scenario import ReachingScenario
from cmp.torque_primitive import EQ10_LEAD, TPParams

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
    per target before the change; tp_P_pre_bump, learning_pre_bump: their covariances and learning
    state (gain, lead, last errors), what a database of learned CMPs keeps (:mod:`cmp.generalisation`).
    clipped: per iteration and target, the control steps at which
    an applied torque was clipped to the URDF's effort limit. limit_margin: the closest any
    executed joint came to its position limits over the whole run [rad] (negative: beyond).
    indices: which of the scenario's targets these are (``run_reaching(targets=...)``), in the
    order of every per-target field; None: all of them, in order. ``detail_target`` is an index of
    the scenario's targets; a part without it has an empty ``tp_history``. :meth:`joined` puts
    parts back together.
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
    tp_P_pre_bump: list[np.ndarray] = field(default_factory=list)  # TP covariances per target before the change, (N,)
    learning_pre_bump: list[LearningState] = field(default_factory=list)  # gain, lead, last errors, per target
    indices: np.ndarray | None = None  # the scenario's targets these are; None: all, in order

    @classmethod
    def joined(cls, parts: Sequence[ReachingResult]) -> ReachingResult:
        """One result from parts that learned disjoint targets of the same run (the same scenario,
        iterations and change), together every target in order: what the whole run would have
        given, since every target learns on its own (a batch's arms do not interact)."""
        index = np.concatenate([p.indices if p.indices is not None else np.arange(len(p.targets)) for p in parts])
        if not np.array_equal(np.sort(index), np.arange(len(index))):
            raise ParameterError(f"the parts must hold every target once, got targets {index.tolist()}")
        first = parts[0]
        if any(p.bump_at != first.bump_at or p.detail_target != first.detail_target for p in parts):
            raise ParameterError("the parts are not of the same run")
        order = np.argsort(index, kind="stable")

        def rows(name: str) -> np.ndarray:
            return np.ascontiguousarray(np.concatenate([getattr(p, name) for p in parts], axis=0)[order])

        def columns(name: str) -> np.ndarray:  # C order, as a whole run's: a mean over targets sums in that order
            return np.ascontiguousarray(np.concatenate([getattr(p, name) for p in parts], axis=1)[:, order])

        def items(name: str) -> list:
            every = [x for p in parts for x in getattr(p, name)]
            return [every[i] for i in order]

        detail = next(p for p in parts if p.indices is None or first.detail_target in p.indices)
        diverged: list[list[str | None]] = [sum(rs, []) for rs in zip(*(p.diverged for p in parts))]
        clipped = None if any(p.clipped is None for p in parts) else columns("clipped")
        return cls(
            rows("targets"),
            columns("rms_error"),
            columns("max_error"),
            [[row[i] for i in order] for row in diverged],
            first.bump_at,
            items("first"),
            items("pre_bump"),
            items("last"),
            detail.tp_history,
            items("ideal"),
            rows("tp_vs_id"),
            rows("tp_vs_rnea"),
            rows("feedback"),
            rows("posture"),
            items("tp_weights_pre_bump"),
            first.detail_target,
            clipped,
            min(p.limit_margin for p in parts),
            items("tp_P_pre_bump"),
            items("learning_pre_bump"),
        )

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
    targets: Sequence[int] | None = None,
) -> ReachingResult:
    """Learn every target's CMP over ``iterations`` iterations from zero TPs.

    ``targets``: indices of the scenario's targets to learn (None: all). Every target learns on its
    own, so parts run apart (in two processes, say) and :meth:`ReachingResult.joined` give the
    numbers of the whole run, bit for bit.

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
    every = sc.targets()
    indices = None if targets is None else np.asarray(targets, int)
    if indices is not None and (
        indices.ndim != 1
        or len(np.unique(indices)) != len(indices)
        or not np.all((0 <= indices) & (indices < len(every)))
    ):
        raise ParameterError(f"targets must be distinct indices of the {len(every)} targets, got {targets!r}")
    goals = every if indices is None else every[indices]
    T = len(goals)
    # the detail target's place among these targets (None: not among them)
    hits = np.arange(len(every)) if indices is None else indices
    detail = int(np.flatnonzero(hits == detail_target)[0]) if detail_target in hits else None
    rms, mx = np.full((iterations, T), np.nan), np.full((iterations, T), np.nan)
    diverged: list[list[str | None]] = [[None] * T for _ in range(iterations)]
    primitives = [sc.primitive(t, arm.n) for t in goals]
    shape = primitives[0].feedforward().shape
    tp_hist = np.zeros((iterations,) + shape if detail is not None else (0,) + shape)
    pre_iter = (bump_at - 1) if bump_at and bump_at <= iterations else iterations
    first: list[Execution] = []
    pre: list[Execution] = []
    ideal: list[np.ndarray] = []
    weights: list[np.ndarray] = []
    covariances: list[np.ndarray] = []
    states: list[LearningState] = []
    tp_vs_id, tp_vs, feedback, posture = np.zeros(T), np.zeros(T), np.zeros(T), np.zeros(T)
    clipped = np.zeros((iterations, T), int)
    margin = float("inf")
    for i in range(iterations):
        robot = bumped if bump_at and i + 1 >= bump_at else arm
        if detail is not None:
            tp_hist[i] = primitives[detail].feedforward()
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
            covariances = [c.tp.P.copy() for c in primitives]
            states = [c.learning_state() for c in primitives]
        if progress:
            progress((i + 1) * T, iterations * T)
    last = executions
    return ReachingResult(
        goals,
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
        covariances,
        states,
        indices,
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
