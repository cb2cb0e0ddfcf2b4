"""Stability of the sampled feedback loop of Eq. (8), linearised about a posture.

The controller samples (q, q') every control step dt and holds its torque over ``substeps``
physics steps of semi-implicit Euler (:mod:`cmp.simulation`). About a posture q, with the
feed-forward torque cancelling the motion's own dynamics, the error x = (dq, dq') obeys

    tau = -(K_P dq + K_D dq'),   K_P = J# Kp J + N Kq,   K_D = J# Kd J + N Kn       Eq. (8), linearised
    M(q) dq'' = tau

and one control step maps x_k to x_(k+1) = (Phi - Gamma [K_P K_D]) x_k, with Phi and Gamma the
exact transition of the substeps (v += h M^-1 tau, q += h v). The loop is stable when the
spectral radius of that matrix is below 1. The largest radius over the postures of a path is
how the high-gain baseline is bounded (:func:`cmp.wall_test.tune_high_gain`); it uses the
arm's model, as a control engineer's analysis would, never the learning law.
"""

from __future__ import annotations

import numpy as np

from cmp.arm import PlanarArm
from cmp.controller import Gains


def loop_matrix(arm: PlanarArm, q: np.ndarray, gains: Gains, dt: float, substeps: int) -> np.ndarray:
    """The one-control-step error transition (2n, 2n) of the linearised loop at posture q."""
    n, h = arm.n, dt / substeps
    J = arm.jacobian(q)
    Jp = J.T @ np.linalg.inv(J @ J.T)
    N = np.eye(n) - Jp @ J
    KP = gains.kp * Jp @ J + gains.kq * N
    KD = gains.kd * Jp @ J + gains.kn * N
    Minv = np.linalg.inv(arm.mass_matrix(q))
    A = np.block([[np.eye(n), h * np.eye(n)], [np.zeros((n, n)), np.eye(n)]])
    B = np.vstack([h * h * Minv, h * Minv])
    Phi, Gamma = np.eye(2 * n), np.zeros((2 * n, n))
    for _ in range(substeps):
        Phi, Gamma = A @ Phi, A @ Gamma + B
    return Phi - Gamma @ np.hstack([KP, KD])


def spectral_radius(arm: PlanarArm, qs: np.ndarray, gains: Gains, dt: float, substeps: int) -> float:
    """The largest spectral radius of :func:`loop_matrix` over the postures qs (K, n) or (n,)."""
    qs = np.atleast_2d(np.asarray(qs, float))
    return max(float(np.max(np.abs(np.linalg.eigvals(loop_matrix(arm, q, gains, dt, substeps))))) for q in qs)
