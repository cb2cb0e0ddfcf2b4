"""Torque primitives, Eq. (9), learned with the feedback error of Eq. (10) of [Petric2014]_.

    tau_f(phi) = sum_i psi_i(phi) w_i / sum_i psi_i(phi)                     Eq. (9)
    e(t) = J# (alpha_t (y_d - y) + beta_t (y_d' - y'))                      Eq. (10)

one primitive per joint, the error fed into the recursive regression of Eqs. (5)-(6) after
each execution.

Departures from the paper, each measured in the README:

(1) **The learning error** (``learning_error="inverse"``, the default). Eq. (10) feeds the
regression a PD image of the task error whose gains (alpha_t = 20, beta_t = 10) have no relation
to the arm: how much torque an error means depends on the arm's inertia, direction and frequency
(the joint-space inertia's eigenvalues span two decades), so one learning gain is too small for
some components and too large for others, and learning from Eq. (10) converges at about 0.65 per
iteration at best. The default feeds instead the torque the execution lacked, the inverse of the
linearised loop (plant-inversion iterative learning control, with the rigid-body model the robot
was given, M along the desired joint path):

    e_k = (tau_k - tau_f,k) + M(q_d,k) ((q_d,k+1' - q_d,k') - (q_k+1' - q_k')) / dt

the feedback torque of Eq. (8) at step k plus the model's inertia times the step's mean
acceleration error (the velocity change the step missed). With an exact model and small errors
one update with gain 1 would remove the error; the TP still learns every torque itself (the
dynamics, gravity, a changed inertia the model does not know): the model only says how much
torque an error means. The mean acceleration over the control step (not the acceleration at its
start) keeps e consistent with the zero-order hold: with the acceleration sampled at the step's
start, learning stalled at 3.1 mm on the paper's scenario, nearly all of it at the fundamental. ``"eq10"`` is the
paper's error, with (2)-(4).
(2) **Learning gain.** Eq. (5)'s increments are scaled by a gain, 0.5 for the first update and
after a jump (:attr:`TPParams.initial_gain`), then adapted (:func:`secant_gain`): 0.5 keeps the
learning loop contractive for a plant up to 4x lighter or any amount heavier than the model
(|1 - g r| < 1 for r in (0, 4)), the margin of 2 the high-gain baseline keeps too; with 1 the
first update overshoots (166 to 242 mm on the paper's scenario, 468 to 915 mm under gravity).
The paper's law is gain 1.
(3) **Forgetting factor** lambda = 0.99 rather than the DMP's 0.995: one execution feeds K = 200
samples, so lambda^K sets how much of the previous iteration the regression remembers (0.13
here, 0.37 with 0.995).
(4) **Phase lead.** The error observed at time t updates the kernels active at the phase of
t - lead rather than t, adapted to the arm's delay (:func:`lead_step`) from 0 (the inverse
error already holds the dynamics' phase) or, for ``"eq10"``, from a quarter period of the
Q band's edge (:data:`EQ10_LEAD`): a torque changes the position only through two
integrations, so the PD error chases the torque that caused it. The paper's law is lead = 0.
(5) **Q-filter** (:func:`q_filter`), as in robust iterative learning control: only harmonics
up to ``learning_bandwidth`` (3.5 Hz) are kept, and they leak by ``leakage`` (0.1 %) x the gain
per update. The paper's law is ``learning_bandwidth=None, leakage=0``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from cmp.errors import ParameterError
from cmp.kernels import VonMisesBasis, weighted_sum
from cmp.params import Bounds, bounded, check_bounds
from cmp.regression import RecursiveRegression, RegressionParams

BAND = 3.5
"""[Hz], the default band of the Q-filter (see :func:`q_filter`)."""


@dataclass(frozen=True)
class TPParams:
    """Parameters of the torque primitive and its learning."""

    basis: VonMisesBasis = field(default_factory=lambda: VonMisesBasis(50))  # Eq. (9)
    regression: RegressionParams = field(default_factory=lambda: RegressionParams(lam=0.99))  # Eqs. (5)-(6)
    alpha_t: float = bounded(
        20.0, 0.0, 1e4, "1/s^2", "learning gain on the position error, Eq. (10)", slider=(0.0, 100.0)
    )
    beta_t: float = bounded(10.0, 0.0, 1e4, "1/s", "learning gain on the velocity error, Eq. (10)", slider=(0.0, 50.0))
    learning_error: Literal["inverse", "eq10"] = "inverse"  # what Eq. (5) is fed (departure, see learning_error)
    initial_gain: float = bounded(
        0.5, 0.2, 10.0, "", "learning gain of the first update and after a jump", slider=(0.2, 2.0)
    )
    lead: float = bounded(0.0, 0.0, 1.0, "s", "phase lead of the first update")
    adaptive_lead: bool = True  # [-], the lead follows the plant's delay (departure, see lead_step)
    lead_max: float = bounded(0.15, 0.0, 1.0, "s", "the largest lead the adaptation may choose")
    adaptive_gain: bool = True  # [-], secant adaptation of the learning gain (departure, see secant_gain)
    gain_bounds: tuple[float, float] = (0.2, 10.0)  # [-], limits of the adapted learning gain
    learning_bandwidth: float | None = BAND  # [Hz], Q-filter band; None: all harmonics (departure, see q_filter)
    leakage: float = bounded(1e-3, 0.0, 0.1, "", "Q-filter leakage per update (departure, see q_filter)")
    dc_leakage: float = bounded(0.0, 0.0, 0.1, "", "extra leakage of the constant torque, with a band only")
    learn_null_space: bool = True  # the error of Eq. (10) includes the joint path's null-space error (departure)

    def __post_init__(self) -> None:
        lo, hi = self.gain_bounds
        if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 < lo <= 1.0 <= hi <= 100.0):
            raise ParameterError(f"gain_bounds must satisfy 0 < low <= 1 <= high <= 100, got {self.gain_bounds!r}")
        check_bounds(self, "TP ")
        if self.learning_error not in LEARNING_ERRORS:
            raise ParameterError(f"learning_error must be one of {LEARNING_ERRORS}, got {self.learning_error!r}")
        if not lo <= self.initial_gain <= hi:
            raise ParameterError(f"initial_gain must be within {self.gain_bounds}, got {self.initial_gain!r}")
        f = self.learning_bandwidth
        if f is not None and not BANDWIDTH.contains(f):
            raise ParameterError(f"learning_bandwidth must be None or in {BANDWIDTH.describe()}, got {f!r}")


LEARNING_ERRORS = ("inverse", "eq10")
"""The learning errors :attr:`TPParams.learning_error` offers (module docstring, departure 1)."""

EQ10_LEAD = 1.0 / (4.0 * BAND)
"""[s], the first lead of the Eq. (10) learning error: a quarter period of the Q band's edge."""

BANDWIDTH = Bounds(0.0, 1e3, "Hz", "Q-filter band; None: all harmonics", lo_open=True)
"""The range of :attr:`TPParams.learning_bandwidth` when it is not None."""


def secant_gain(
    gain: float,
    e_prev: np.ndarray,
    e: np.ndarray,
    bounds: tuple[float, float] = (0.2, 10.0),
    jump: float = 2.0,
    restart: float = 1.0,
) -> float:
    """Adapt the learning gain from how the last update changed the error (departure).

    The last TP update, made with learning gain ``gain`` after the execution whose errors of
    Eq. (10) were ``e_prev``, produced the errors ``e`` in the next execution. For a plant that
    responds linearly to the TP, the gain that would have minimised ||e|| along that update is
    the secant step g* = gain <e_prev, e_prev - e> / ||e_prev - e||^2. The next gain is the
    geometric mean of gain and g*, clipped to ``bounds``: it grows while updates undershoot (a
    heavy arm), shrinks when they overshoot (a light arm, or a high-frequency ripple that
    starts to grow near convergence). When ||e|| grows by more than ``jump`` the dynamics or
    the task changed and the update is no guide: the gain restarts at ``restart``
    (:attr:`TPParams.initial_gain`; 1 is the paper's law).
    The paper's fixed-gain law is ``TPParams(adaptive_gain=False)``.

    Args:
        gain: learning gain used for the last update [-].
        e_prev, e: errors of Eq. (10) of the two executions, same shape (K, n).
    """
    de = e - e_prev
    den = float(np.sum(de * de))
    if np.sqrt(np.sum(e * e)) > jump * np.sqrt(np.sum(e_prev * e_prev)):
        return restart
    if not den > 0:
        return gain  # the update changed nothing measurable: no evidence either way
    g_star = gain * float(-np.sum(e_prev * de)) / den
    lo, hi = bounds
    return float(np.sqrt(gain * min(max(g_star, lo), hi)))


def lead_step(
    lead: float, e_prev: np.ndarray, e: np.ndarray, dt: float, lead_max: float, window: float = 0.12
) -> float:
    """Adapt the phase lead of the update to the delay with which the arm answers it (departure).

    The last update fed e_prev (K, n) with a lead tau: the torque at t was changed by the error
    at t + tau. The error it removed, d = e_prev - e, answers that change after the arm's own
    delay D (two integrations through the feedback loop). The circular cross-correlation
    c(s) = sum_t <d(t), e_prev(t + s)> peaks at s = tau - D: a positive offset says the lead was
    too long, a negative one too short. The next lead moves half of that offset (sub-sample, by a
    parabola through the peak), within [0, lead_max]. The lead stays when the evidence is not
    there: c has no positive value within +-window (a maximum at the window's edge says the lead is off
    by at least that much, and moves it). Model-free: only the two errors.
    """
    K = len(e)
    D, E0 = np.fft.rfft(e_prev - e, axis=0), np.fft.rfft(e_prev, axis=0)
    c = np.fft.irfft(np.sum(np.conj(D) * E0, axis=1), n=K)  # c[s] = sum_t <d(t), e_prev(t + s)>
    w = min(int(round(window / dt)), K // 2 - 1)
    shifts = np.arange(-w, w + 1)
    vals = c[shifts % K]
    i = int(np.argmax(vals))
    if not vals[i] > 0:
        return lead
    frac = 0.0
    if 0 < i < len(vals) - 1:
        a, b, cc = vals[i - 1], vals[i], vals[i + 1]
        curvature = a - 2 * b + cc
        frac = 0.5 * (a - cc) / curvature if curvature < 0 else 0.0
    offset = (shifts[i] + frac) * dt
    return float(np.clip(lead - 0.5 * offset, 0.0, lead_max))


def q_filter(
    w: np.ndarray, omega: float, bandwidth: float | None, leakage: float, dc_leakage: float = 0.0
) -> np.ndarray:
    """The Q-filter of robust iterative learning control on the TP weights (departure).

    The kernels are equally spaced on the phase circle, so the discrete Fourier transform F of
    the weights over the kernel index is the TP's spectrum: harmonic m is m Omega / (2 pi) [Hz].
    After each update the weights are filtered by

        w <- F^-1 diag(q_m) F w,   q_m = (1 - leakage) 1[m Omega / (2 pi) <= f_Q],
                                   q_0 = (1 - leakage) (1 - dc_leakage)               (Q-filter)

    the Q of robust iterative learning control, w_(j+1) = Q (w_j + dw_j), with |q_m| < 1: it
    keeps the learning loop contractive where the update alone is not. Above f_Q the update's
    80 ms phase lead overshoots the plant's phase lag past 90 degrees, so the update makes the
    error grow at any gain; the band limit removes those harmonics. Torques in the arm's null
    space do not show in the error of Eq. (10), so learning leaves them undamped and residual
    errors drift them; the leakage bounds them. ``dc_leakage`` (off by default) makes the constant
    torque (m = 0) leak faster: in the paper's scenario a slow mode led by it and the band's top
    harmonics (4.5-5 Hz) still grows under the uniform leakage alone, past about 1200 iterations;
    dc_leakage = 1e-3 holds the 8-target scenario below 0.93 mm for 2000 iterations (7.7 mm
    without). It is off by default because a constant load needs a constant torque: under
    gravity it costs 26 / 61 mm mean / worst tracking (11 / 24 mm without). It belongs to the
    band-limited filter: with ``bandwidth=None`` it is ignored, so ``bandwidth=None, leakage=0``
    is the identity, the paper's law.

    Args:
        w: weights, shape (N, n). omega: phase velocity Omega [rad/s].
        bandwidth: f_Q [Hz], or None for no band limit. leakage: [-], in [0, 1).
        dc_leakage: extra leakage of harmonic 0 [-], in [0, 1); used only with a bandwidth.
    """
    if bandwidth is None:
        return (1.0 - leakage) * w if leakage else w
    N = len(w)
    f = np.arange(N // 2 + 1) * omega / (2.0 * np.pi)
    q = (1.0 - leakage) * (f <= bandwidth)
    q[0] *= 1.0 - dc_leakage
    W = np.fft.rfft(w, axis=0)
    return np.fft.irfft(q[:, None] * W, n=N, axis=0)  # Q-filter


class TorquePrimitive:
    """One TP per joint: weights w (N, n) and covariances P (N,) of the recursive regression."""

    def __init__(self, n_joints: int, params: TPParams | None = None):
        self.params = params or TPParams()
        self.n_joints = n_joints
        self.regression = RecursiveRegression(self.params.basis.n, n_joints, self.params.regression)

    @property
    def w(self) -> np.ndarray:
        return self.regression.w

    @property
    def P(self) -> np.ndarray:
        return self.regression.P

    def set_state(self, w: np.ndarray, P: np.ndarray) -> None:
        """Load weights (N, n) and covariances (N,), validated."""
        w, P = np.array(w, float), np.array(P, float)
        shape = (self.params.basis.n, self.n_joints)
        if w.shape != shape or P.shape != shape[:1]:
            raise ParameterError(f"TP weights must have shape {shape} and P {shape[:1]}, got {w.shape}, {P.shape}")
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(P)) and np.all(P > 0)):
            raise ParameterError("TP weights must be finite and covariances positive")
        self.regression.w, self.regression.P = w, P

    def torque(self, phi: np.ndarray | float) -> np.ndarray:
        """Eq. (9): tau_f(phi) [N m], shape S + (n,)."""
        return weighted_sum(self.params.basis.activations(phi), self.w)

    def learn(self, phi: np.ndarray, e: np.ndarray, omega: float, gain: float = 1.0) -> None:
        """Feed one execution's errors of Eq. (10) into Eqs. (5)-(6).

        Args:
            phi: phases of the samples [rad], shape (K,).
            e: errors of Eq. (10), shape (K, n).
            omega: phase velocity Omega [rad/s], to turn the lead into a phase.
            gain: learning gain scaling the increments [-].
        """
        self.update(self.params.basis.activations(phi - omega * self.params.lead), e, omega, gain)

    def update(self, psi_seq: np.ndarray, e: np.ndarray, omega: float, gain: float = 1.0) -> None:
        """Eqs. (5)-(6) with the kernel activations psi_seq (K, N) of the (lagged) samples, then
        the Q-filter of :func:`q_filter`."""
        self.regression.update_many(psi_seq, e, gain)  # Eqs. (5)-(6)
        p = self.params
        leak = min(p.leakage * gain, 0.5)  # sigma-modification: leakage in proportion to the step
        self.regression.w = q_filter(self.regression.w, omega, p.learning_bandwidth, leak, p.dc_leakage)
