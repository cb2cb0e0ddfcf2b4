"""The unforeseen wall of Sec. 3 of [Petric2014]_ (Fig. 3 right): the learned CMP against high-gain
feedback, the same law (Eq. 8) without TP and with stiffer task gains.

- :func:`collision_test`: a given CMP against the baseline, at the CMP's own control period (the
  stiffest baseline that keeps a gain margin of 2, :func:`tune_high_gain`) or at another one.
- :func:`run_wall`: learn (or load) one target's CMP of a :class:`~cmp.experiments.ReachingScenario`,
  then run the collision test.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike

from cmp.arm import PlanarArm
from cmp.contact import Wall
from cmp.controller import Gains
from cmp.execution import Execution
from cmp.experiments import ReachingScenario
from cmp.learning import CMPParams, CompliantMovementPrimitive, batch_steps, drain
from cmp.periodic_dmp import PeriodicDMP
from cmp.simulation import SimParams
from cmp.stability import spectral_radius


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
    """The largest s >= 1 (bisection in log s, to 1 %) for which stiffer(base, s).times(margin) keeps
    the sampled loop stable at every posture (:func:`cmp.stability.spectral_radius` < 1); 1 when
    even the CMP's own gains lack the margin (a light arm)."""

    def stable(s: float) -> bool:
        return spectral_radius(arm, postures, stiffer(base, s).times(margin), sim.dt, sim.substeps) < 1.0

    lo, hi = 1.0, _max_factor(base.times(margin))
    if hi <= lo or not stable(lo):
        return lo
    if stable(hi):
        return hi
    while hi / lo > 1.01:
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
    postures = path.q[:: max(1, len(path.q) // 10)] if path is not None else np.atleast_2d(q0)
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
    wall = wall_across_path(cmp_.dmp.y0, goal, fraction, stiffness=stiffness, damping=damping)
    cmp_free, cmp_wall = drain(batch_steps([cmp_, cmp_], arm, q0, [None, wall]))  # free and walled, one batch
    sim = baseline_sim or cmp_.params.sim
    margin = GAIN_MARGIN if baseline_sim is None else None
    gains_hg, baseline, matched, reached = tune_high_gain(
        cmp_.dmp, arm, q0, cmp_free.rms_error, cmp_.params.gains, sim, margin=margin
    )
    hg_free, hg_wall = drain(batch_steps([baseline, baseline], arm, q0, [None, wall], [gains_hg, gains_hg]))
    return WallResult(wall, cmp_wall, hg_wall, cmp_free, hg_free, gains_hg, sim.dt, matched, reached)


__all__ = [
    "GAIN_MARGIN",
    "HIGH_GAIN_1KHZ",
    "WallResult",
    "collision_test",
    "run_wall",
    "stable_factor",
    "stiffer",
    "tune_high_gain",
    "wall_across_path",
]
