"""The high-gain baseline of the wall test (Sec. 3 of [Petric2014]_, Fig. 3 right): pure feedback,
the law of Eq. (8) without TP and with stiffer task gains, and the search for its gains.

- :func:`stiffest_with_margin`: along the sampled loop of :mod:`cmp.stability`, the stiffest task
  gains that keep a gain margin, for every task damping.
- :func:`tune_high_gain`: the softest gains that track as well as the CMP in free space (or the
  most accurate stable ones that survive the wall), each candidate run as one arm of a batch.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from cmp.contact import Wall
from cmp.controller import Gains
from cmp.execution import Execution
from cmp.learning import CMPParams, CompliantMovementPrimitive, batch_steps, drain
from cmp.periodic_dmp import PeriodicDMP
from cmp.robot import Robot
from cmp.simulation import SimParams
from cmp.stability import SampledLoop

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


DAMPINGS = tuple(float(f) for f in np.geomspace(0.25, 4.0, 9))
"""The task dampings the baseline at the CMP's control period is chosen among, as factors of the
CMP's Kd (x0.25 to x4, geometric)."""


NEUTRAL = 1.0 + 1e-9
"""A loop whose spectral radius is below this is stable: a radius of 1 to rounding is the neutral
self-motion of a null space without stiffness (Kq = 0, the paper's law), which does not grow."""

SOFTER = tuple(float(f) for f in 2.0 ** -np.arange(0.0, 2.5, 0.5))
"""Each damping's baseline candidates: the stiffest Kp with the margin and these fractions of it
(1 to 1/4 in steps of sqrt 2), since the margin is linear and the stiffest may not survive the wall."""


def stiffest_with_margin(loop: SampledLoop, base: Gains, margin: float = GAIN_MARGIN) -> list[Gains]:
    """For every task damping Kd = base.kd x f (f in :data:`DAMPINGS`), the largest task stiffness
    Kp >= base.kp whose gains keep the margin (``loop.radius(g.times(margin)) <`` :data:`NEUTRAL`; found by a
    doubling scan from base.kp, then bisection in log Kp to 1 %). A damping with which even
    base.kp lacks the margin gives nothing; the null-space gains stay the CMP's.

    Why both gains: at a 10 ms control period the sampled derivative term bounds Kd on its own
    (Kd x dt against the lightest task inertia), long before the stiffness bounds Kp. A baseline
    that keeps the damping ratio (Kd growing with sqrt(Kp)) stops where Kd does, at a few
    hundred N/m; one that chooses Kd goes an order of magnitude stiffer and tracks that much better.
    """
    top = 1e7 * (1 - 1e-9) / margin  # gains x margin must stay valid Gains

    def stable(kp: float, kd: float) -> bool:
        return loop.radius(replace(base, kp=kp, kd=kd).times(margin)) < NEUTRAL

    out = []
    for f in DAMPINGS:
        kd = base.kd * f
        if kd > top or not stable(base.kp, kd):
            continue
        lo = base.kp
        hi = min(2.0 * lo, top)
        while hi < top and stable(hi, kd):
            lo, hi = hi, min(2.0 * hi, top)
        if stable(hi, kd):
            lo = hi
        while hi / lo > 1.01:
            mid = float(np.sqrt(lo * hi))
            lo, hi = (mid, hi) if stable(mid, kd) else (lo, mid)
        out.append(replace(base, kp=lo, kd=kd))
    return out


def tune_high_gain(
    dmp: PeriodicDMP,
    arm: Robot,
    q0: np.ndarray,
    rms_goal: float,
    base: Gains,
    sim: SimParams,
    points: int = 16,
    refine_points: int = 8,
    rounds: int = 2,
    margin: float | None = GAIN_MARGIN,
    wall: Wall | None = None,
) -> tuple[Gains, CompliantMovementPrimitive, bool, float | None]:
    """The softest pure-feedback gains whose free-space RMS error is <= rms_goal, at the control
    step of ``sim``; a diverged execution counts as not accurate. Gains never leave the range
    Gains accepts.

    Without a ``margin`` the family is stiffer(base, s) (task bandwidth x s at the same damping
    ratio), s in [1, s_max] on a geometric grid of ``points``: the first accurate one is refined
    between it and the grid point below ``rounds`` times. With a ``margin`` the candidates are,
    for every damping, :func:`stiffest_with_margin` along the sampled loop of the movement's
    joint path and the :data:`SOFTER` fractions of its Kp, run in free space in one batch and
    ranked by their error; given a ``wall``, they are run against it, the most accurate first,
    a few at a time, and the first whose collision does not diverge is the baseline (the margin
    is linear and about the path: pressed on a wall with the reference 0.4 m behind it, the
    stiffest of them whip the arm through its null space past the joint-speed limit). When it is
    not accurate enough it is returned marked not accuracy-matched (at 10 ms, always so far);
    otherwise the softest Kp at the damping of the softest accurate candidate is found by the
    same grid search along Kp (kept if it survives the wall too). With no survivor, the CMP's own
    gains are the baseline. When no damping keeps the margin even at the CMP's own Kp (a light
    arm), the candidates keep stability alone, and the margin returned is 1.
    Returns (gains, a TP-less primitive on that control step, accuracy_matched, margin reached).
    """
    baseline = CompliantMovementPrimitive(dmp, arm.n, CMPParams(gains=base, sim=sim))
    found = _search(baseline, arm, q0, rms_goal, base, points, refine_points, rounds, margin, wall)
    return found.gains, baseline, found.matched, found.margin


@dataclass(frozen=True, eq=False)
class _Found:
    """What :func:`_search` chose, with the executions of those gains it ran on the way (None:
    not run, in free space or against the wall)."""

    gains: Gains
    matched: bool
    margin: float | None
    free: Execution | None = None
    walled: Execution | None = None


def _search(
    baseline: CompliantMovementPrimitive,
    arm: Robot,
    q0: np.ndarray,
    rms_goal: float,
    base: Gains,
    points: int,
    refine_points: int,
    rounds: int,
    margin: float | None,
    wall: Wall | None,
) -> _Found:
    """:func:`tune_high_gain` with the TP-less primitive given (on the baseline's control step)."""
    sim = baseline.params.sim
    free_of: dict[Gains, Execution] = {}  # every whole free-space run, by its gains
    walled_of: dict[Gains, Execution] = {}

    def runs(gains: list[Gains], rms_limit: float | None = None) -> list[Execution]:
        new = [g for g in dict.fromkeys(gains) if g not in free_of]  # a whole run is never repeated
        stopped: dict[Gains, Execution] = {}
        if new:
            out = drain(batch_steps([baseline] * len(new), arm, q0, gains=new, rms_limit=rms_limit))
            free_of.update((g, ex) for g, ex in zip(new, out) if ex.diverged is None)
            stopped.update((g, ex) for g, ex in zip(new, out) if ex.diverged is not None)
        return [free_of[g] if g in free_of else stopped[g] for g in gains]

    def error(ex: Execution) -> float:
        return ex.rms_error if ex.diverged is None else np.inf

    def found(gains: Gains, matched: bool, margin: float | None) -> _Found:
        return _Found(gains, matched, margin, free_of.get(gains), walled_of.get(gains))

    if margin is None:
        family, s_max = (lambda s: stiffer(base, s)), _max_factor(base)
        return found(*_softest_accurate(family, s_max, runs, rms_goal, points, refine_points, rounds), margin)
    path = baseline.joint_path(arm, q0)
    postures = path.q[:: max(1, len(path.q) // 10)] if path is not None else np.atleast_2d(q0)
    loop = SampledLoop(arm, postures, sim.dt, sim.substeps)
    edges = stiffest_with_margin(loop, base, margin)
    if not edges:  # a light arm: even the CMP's own Kp lacks the margin; stability alone is asked then
        margin = 1.0
        edges = stiffest_with_margin(loop, base, margin)
    softer = (replace(e, kp=max(base.kp, e.kp * f)) for e in edges for f in SOFTER)
    candidates = list({(g.kp, g.kd): g for g in softer}.values())
    if not candidates:  # not even stable: the CMP's own gains are the baseline
        return found(base, False, margin)
    errors = [error(ex) for ex in runs(candidates)]
    ranked = [candidates[i] for i in np.argsort(errors, kind="stable") if np.isfinite(errors[i])]

    def survivors(gains: list[Gains]) -> list[Gains]:
        if wall is None:
            return gains
        hits = drain(batch_steps([baseline] * len(gains), arm, q0, [wall] * len(gains), gains=gains))
        walled_of.update((g, hit) for g, hit in zip(gains, hits))
        return [g for g, hit in zip(gains, hits) if hit.diverged is None]

    # the most accurate survivor: the ranked candidates against the wall, a few at a time
    best = next((ok[0] for i in range(0, len(ranked), 4) if (ok := survivors(ranked[i : i + 4]))), None)
    if best is None:
        return found(base, False, margin)
    error_of = dict(zip(((g.kp, g.kd) for g in candidates), errors))
    if error_of[(best.kp, best.kd)] > rms_goal:
        return found(best, False, margin)
    top = min((g for g in ranked if error_of[(g.kp, g.kd)] <= rms_goal), key=lambda g: g.kp)
    family, s_max = (lambda s: replace(top, kp=base.kp * s * s)), float(np.sqrt(top.kp / base.kp))
    gains, matched = _softest_accurate(family, s_max, runs, rms_goal, points, refine_points, rounds)
    return found(gains, matched, margin) if survivors([gains]) else found(best, True, margin)


def _softest_accurate(family, s_max, runs, rms_goal, points, refine_points, rounds) -> tuple[Gains, bool]:
    """The grid search of :func:`tune_high_gain` along ``family(s)``, s in [1, s_max]: the gains
    and whether they are accurate. It asks of each run only whether its RMS error is within
    rms_goal, so a run stops as soon as it is sure to miss it (``rms_limit``)."""

    def first_good(factors: np.ndarray) -> int | None:
        executions = runs([family(float(f)) for f in factors], rms_limit=rms_goal)
        good = [ex.diverged is None and ex.rms_error <= rms_goal for ex in executions]
        return good.index(True) if True in good else None

    factors = np.geomspace(1.0, s_max, points) if s_max > 1.0 else np.array([1.0])
    i = first_good(factors)
    if i is None:
        return family(s_max), False
    for _ in range(rounds if i > 0 else 0):
        lo, hi = factors[i - 1], factors[i]
        factors = np.geomspace(lo, hi, refine_points + 1)[1:]  # hi itself is known to be good
        i = first_good(factors)
        assert i is not None
        if i == 0:
            factors = np.concatenate([[lo], factors])
            i = 1
    return family(float(factors[i])), True


__all__ = ["DAMPINGS", "GAIN_MARGIN", "NEUTRAL", "SOFTER", "stiffer", "stiffest_with_margin", "tune_high_gain"]
