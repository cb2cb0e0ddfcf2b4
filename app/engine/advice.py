"""What to tell the user when learning diverged and the automatic recoveries did not help.

Two causes are told apart by the arm's model, as a control engineer would tell them apart:

- **The feedback loop itself is unstable** at these gains and the control period: the spectral
  radius of the sampled loop of Eq. (8) (:func:`cmp.stability.spectral_radius`) reaches 1 along
  the target's path. Learning cannot help; the advice is half the largest common scaling of the
  feedback gains a user sets (Kp, Kd, Kn) that keeps the radius below 1 (bisection): a gain
  margin of 2. Without damping no scaling is stable; the advice is then the preset's gains.
- **The loop is stable, the learning is not**: the TP's update overshoots. With the default
  learning error the update is proportional to the learning gain the user sets (``initial_gain``,
  from which it adapts and to which it returns after a jump), so the advice is to bring it down
  to the preset's, or to 1/4 if it is there already; with Eq. (10)'s error the update is
  proportional to alpha_t and beta_t, and the advice is the same for each of them. Either way it
  says to Reset TP: the weights left after repeated divergence (each rollback keeps the last
  that executed without diverging, at errors of a metre) diverge again at any gain.

Every advice names values the user can type, and the tests follow each one to convergence.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from cmp.controller import Gains
from cmp.learning import CompliantMovementPrimitive, LearningState
from cmp.stability import spectral_radius

if TYPE_CHECKING:
    from app.engine.setup import Setup


def loop_radius(setup: Setup, j: int, gains: Gains) -> float:
    """The largest spectral radius of the sampled feedback loop along target j's joint path."""
    c, sim = setup.cmps[j], setup.scenario.cmp.sim
    path = c.joint_path(setup.arm, setup.q0(j))
    qs = setup.q0(j)[None, :] if path is None else path.q[:: max(1, len(path.q) // 20)]
    return spectral_radius(setup.arm, qs, gains, sim.dt, sim.substeps)


def feedback_times(gains: Gains, f: float) -> Gains:
    """Kp, Kd and Kn x f: the gains a user sets (Ki, an acceleration gain, and Kq kept)."""
    return Gains(gains.kp * f, gains.kd * f, gains.ki, gains.kn * f, gains.kq)


def stable_factor(setup: Setup, j: int, gains: Gains) -> float | None:
    """The largest stable f of feedback_times(gains, f) on the grid f = 2^-k (k = 1..14), refined
    towards the unstable 2^-(k-1) by bisection to 2 %; None when none is stable (an undamped
    loop: scaling adds no damping; stability need not hold at small f, as Kq is not scaled)."""

    def stable(f: float) -> bool:
        return loop_radius(setup, j, feedback_times(gains, f)) < 1.0

    lo = next((2.0**-k for k in range(1, 15) if stable(2.0**-k)), None)
    if lo is None:
        return None
    hi = 2.0 * lo
    while hi / lo > 1.02:
        mid = float(np.sqrt(lo * hi))
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


def advice(setup: Setup, j: int) -> str:
    """One sentence: what to change so that learning target j converges (module docstring)."""
    g = setup.gains
    try:
        rho = loop_radius(setup, j, g)
    except Exception:  # noqa: BLE001 - a path through a singularity: no analysis, plain advice
        rho = float("nan")
    dt_ms = setup.scenario.cmp.sim.dt * 1e3
    if np.isfinite(rho) and rho >= 1.0:
        unstable = (
            f"the feedback loop is unstable at these gains with the {dt_ms:.0f} ms control period "
            f"(spectral radius {rho:.3g} > 1 along target {j}'s path)"
        )
        f = stable_factor(setup, j, g)
        if f is not None:
            f *= 0.5  # a gain margin of 2
            return f"{unstable}; set Kp {g.kp * f:.3g}, Kd {g.kd * f:.3g}, Kn {g.kn * f:.3g} (all x{f:.2g}) and Start"
        p = setup.scenario.cmp.gains
        if loop_radius(setup, j, Gains(p.kp, p.kd, g.ki, p.kn, g.kq)) < 1.0:
            return f"{unstable} and too little damped to scale; set Kp {p.kp:g}, Kd {p.kd:g}, Kn {p.kn:g} and Start"
        return f"{unstable}; lower Kp and raise Kd, then Start"
    t, ref = setup.tp_params, setup.scenario.cmp.tp
    if t.learning_error == "inverse":
        gain = min(t.initial_gain, ref.initial_gain)
        gain = t.initial_gain / 4 if gain == t.initial_gain else gain  # at or below the preset's: a quarter
        return (
            "learning overshoots at this learning gain, and the weights it left are no start; "
            f"Reset TP, set initial_gain {gain:.3g}, and Start"
        )
    alpha, beta = min(t.alpha_t, ref.alpha_t), min(t.beta_t, ref.beta_t)
    if (alpha, beta) == (t.alpha_t, t.beta_t):  # at or below the preset's already: a quarter
        alpha, beta = t.alpha_t / 4, t.beta_t / 4
    return (
        "learning overshoots at these TP gains even at the lowest adapted learning gain, and the "
        f"weights it left are no start; Reset TP, set alpha_t {alpha:.3g} and beta_t {beta:.3g}, and Start"
    )


def halve_learning_gains(cmps: Sequence[CompliantMovementPrimitive]) -> float:
    """Every target's adapted learning gain halved (within its bounds), its adapted lead kept and
    no last errors (so the next gain is not adapted from them); returns the largest gain now."""
    top = 0.0
    for c in cmps:
        gain = max(c.tp.params.gain_bounds[0], c.learning_gain / 2.0)
        c.restore_learning_state(LearningState(gain, None, c.learning_state().lead))
        top = max(top, gain)
    return top
