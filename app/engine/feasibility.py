"""Making a taught path one the lab can learn: smoothed to what the primitives resolve, and slowed
to what the arm tracks under the current gains.

A dragged path is a piecewise-linear record of pointer events (viser sends one every ~50 ms) with a
hand's tremor on it, and as fast as the hand was. Two rules turn the closed period (K samples at
the control step dt, period T = K dt) into a reference:

**Smoothing.** The DMP and the TP each spread N von Mises kernels exp(h (cos(phi - c_i) - 1))
evenly over the phase circle (Eq. 3). Their weighted sum reproduces harmonic m of a pattern of
weights attenuated by about exp(-m^2 / (2 h)) (the kernel's Fourier series, I_m(h) / I_0(h)),
at half amplitude at m = sqrt(2 h ln 2), and it resolves no more than N/2 oscillations per period
(one kernel per half wave). So harmonic m of the path is kept up to m_c = min(N/2,
sqrt(2 h ln 2)) of the coarser basis: 13.2 for the lab's 50 kernels of width h = 2.5 N. The TP
learns nothing above its Q-filter's band f_Q (:func:`cmp.torque_primitive.q_filter`), so m_c is
also at most f_Q T. The filter is a 2nd-order Butterworth run forwards and backwards round
the period, |H(m)| = 1 / (1 + (m / m_c)^4): zero phase (the path is not delayed), -6 dB at m_c.
The path is a Fourier series then, so its velocity and acceleration are the series' exact
derivatives (no finite differences of the tremor).

**Slowing.** The feedback loop of Eq. (8) before anything is learned is a mass-spring-damper
with natural frequency omega_n = sqrt(Kp / m_eff), m_eff the largest eigenvalue of the
task-space inertia (J M^-1 J^T)^-1 along the path. A movement time-scaled with omega_n sees the
same loop (dynamic similarity): speeds scale with omega_n, accelerations with omega_n^2. The
preset's own reach-and-return is the movement these gains are known to learn, so the taught
path may be at most as fast, relative to its loop, as that reference:
v_max = v_ref r, a_max = a_ref r^2 with r = omega_n / omega_n,ref (r = 1 at the preset's gains
and arm). Where the path exceeds either, the whole period is stretched uniformly by
s = max(v / v_max, sqrt(a / a_max)) (uniform, so the path keeps its shape and its rhythm).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cmp.controller import Gains
from cmp.experiments import ReachingScenario
from cmp.joint_path import PostureParams, resolve
from cmp.kernels import VonMisesBasis
from cmp.robot import Robot
from cmp.robots import make_robot
from cmp.trajectory import Trajectory, reach_and_return


@dataclass(frozen=True)
class Limits:
    """What the arm tracks under the current gains (module docstring): peak speed and acceleration."""

    v_max: float  # [m/s]
    a_max: float  # [m/s^2]
    omega_n: float  # [rad/s], sqrt(Kp / m_eff) along the path
    omega_ref: float  # [rad/s], the same for the preset's reach at the preset's gains


@dataclass(frozen=True)
class Feasibility:
    """What was done to a taught path, and why (all SI units)."""

    return_s: float  # duration of the return added to close the path [s] (0: it was closed)
    harmonics: int  # m_c, harmonics kept (-6 dB)
    cutoff_hz: float  # m_c / T of the final period [Hz]
    smoothing_m: float  # RMS distance of the smoothed path from the drawn one [m]
    slow_factor: float  # s >= 1
    period_s: float  # the final period [s]
    v_peak: float  # peak speed of the smoothed path before slowing [m/s]
    a_peak: float  # peak acceleration before slowing [m/s^2]
    limits: Limits | None  # None: no feedback to compare with (Kp = 0)

    def message(self) -> str:
        """One sentence for the user: what was changed."""
        parts = []
        if self.return_s > 0:
            parts.append(f"closed by a {self.return_s:.1f} s return to its start")
        parts.append(
            f"smoothed (cut-off {self.cutoff_hz:.2g} Hz, {self.harmonics} harmonics; "
            f"moved {self.smoothing_m * 1e3:.1f} mm RMS)"
        )
        lim = self.limits
        if lim is None:
            parts.append("not slowed (Kp = 0: no feedback bandwidth to compare with)")
        elif self.slow_factor > 1.0:
            parts.append(
                f"slowed {self.slow_factor:.2f}x to {self.period_s:.1f} s to keep speed below "
                f"{lim.v_max:.2g} m/s and acceleration below {lim.a_max:.2g} m/s^2 (it reached "
                f"{self.v_peak:.2g} m/s, {self.a_peak:.2g} m/s^2)"
            )
        else:
            parts.append(
                f"not slowed: {self.v_peak:.2g} m/s, {self.a_peak:.2g} m/s^2 are within "
                f"{lim.v_max:.2g} m/s, {lim.a_max:.2g} m/s^2"
            )
        return "; ".join(parts)


def harmonic_cutoff(bases: Sequence[VonMisesBasis], period: float, bandwidth: float | None) -> float:
    """m_c = min(N / 2, sqrt(2 h ln 2), f_Q T) over the bases: the highest harmonic the primitives
    reproduce at half amplitude or more and the TP learns (module docstring)."""
    m_c = min(min(b.n / 2.0, float(np.sqrt(2.0 * b.width * np.log(2.0)))) for b in bases)
    return m_c if bandwidth is None else min(m_c, bandwidth * period)


def lowpass_periodic(y: np.ndarray, dt: float, m_c: float, n_out: int | None = None) -> Trajectory:
    """The zero-phase low-pass of the module docstring on one period y (K, D) at step dt,
    resampled to ``n_out`` samples at the same step (the period stretched by n_out / K), with
    the exact derivatives of the filtered Fourier series."""
    K = len(y)
    n_out = max(n_out or K, K)  # only ever stretched: no surviving harmonic is dropped
    Y = np.fft.rfft(y, axis=0)
    m = np.arange(len(Y))
    Y = Y / (1.0 + (m / m_c) ** 4)[:, None] * (n_out / K)  # zero phase; irfft pads the longer grid
    w = 2.0 * np.pi * np.arange(len(Y)) / (n_out * dt)  # [rad/s] of each harmonic
    pos = np.fft.irfft(Y, n=n_out, axis=0)
    vel = np.fft.irfft(1j * w[:, None] * Y, n=n_out, axis=0)
    acc = np.fft.irfft(-(w**2)[:, None] * Y, n=n_out, axis=0)
    return Trajectory(dt, pos, vel, acc)


def effective_mass(arm: Robot, qs: np.ndarray) -> float:
    """The largest eigenvalue of the task-space inertia (J M^-1 J^T)^-1 over the postures qs [kg]."""
    worst = 0.0
    for q in qs:
        J = arm.jacobian(q)
        lam = np.linalg.inv(J @ np.linalg.solve(arm.mass_matrix(q), J.T))
        worst = max(worst, float(np.linalg.eigvalsh(0.5 * (lam + lam.T)).max()))
    return worst


def peaks(traj: Trajectory) -> tuple[float, float]:
    """Peak speed [m/s] and acceleration [m/s^2] along a trajectory."""
    return float(np.linalg.norm(traj.yd, axis=1).max()), float(np.linalg.norm(traj.ydd, axis=1).max())


def slow_factor(v: float, a: float, limits: Limits | None) -> float:
    """s = max(1, v / v_max, sqrt(a / a_max)) (module docstring)."""
    if limits is None:
        return 1.0
    return max(1.0, v / limits.v_max, float(np.sqrt(a / limits.a_max)))


def reference_motion(sc: ReachingScenario) -> tuple[float, float, float]:
    """(v_ref [m/s], a_ref [m/s^2], omega_ref [rad/s]): the peak speed and acceleration of the
    preset's reaches and sqrt(Kp / m_eff) of its loop at the preset's gains and arm, the
    movement these gains are known to learn (module docstring)."""
    arm = make_robot(sc.robot, sc.arm)
    q0 = sc.initial_configuration(arm)
    v = a = m = 0.0
    for t in sc.targets():
        reach = reach_and_return(sc.y0, t, sc.period, sc.cmp.sim.dt)
        path = resolve(arm, q0, reach, sc.cmp.posture or PostureParams())
        v, a = max(v, peaks(reach)[0]), max(a, peaks(reach)[1])
        m = max(m, effective_mass(arm, path.q[::5]))
    return v, a, float(np.sqrt(sc.cmp.gains.kp / m))


def limits_along(
    sc: ReachingScenario, arm: Robot, gains: Gains, reference: tuple[float, float, float], traj: Trajectory
) -> Limits | None:
    """:class:`Limits` of ``arm`` (its current dynamics) under ``gains`` along traj, from the
    joint path the controller will track (None with Kp = 0: no feedback bandwidth)."""
    if gains.kp <= 0:
        return None
    v_ref, a_ref, omega_ref = reference
    q0 = arm.inverse_kinematics(traj.y[0], sc.q0_seed)  # raises if the start is unreachable
    path = resolve(arm, q0, traj, sc.cmp.posture or PostureParams())
    omega = float(np.sqrt(gains.kp / effective_mass(arm, path.q[:: max(1, len(path.q) // 200)])))
    r = omega / omega_ref
    return Limits(v_ref * r, a_ref * r * r, omega, omega_ref)
