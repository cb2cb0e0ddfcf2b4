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

from cmp.controller import Gains
from cmp.robot import Robot


class SampledLoop:
    """The linearised loop of Eq. (8) at a set of postures, with everything that does not depend
    on the gains computed once (the substeps' transition, J# J and N per posture), so that the
    spectral radius of another set of gains costs a few small products and eigenvalues."""

    def __init__(self, arm: Robot, qs: np.ndarray, dt: float, substeps: int):
        qs = np.atleast_2d(np.asarray(qs, float))
        n, h = arm.n, dt / substeps
        A = np.block([[np.eye(n), h * np.eye(n)], [np.zeros((n, n)), np.eye(n)]])
        phis, gammas, tasks = [], [], []
        for q in qs:
            J = arm.jacobian(q)
            tasks.append(J.T @ np.linalg.inv(J @ J.T) @ J)  # J# J
            Minv = np.linalg.inv(arm.mass_matrix(q))
            B = np.vstack([h * h * Minv, h * Minv])
            Phi, Gamma = np.eye(2 * n), np.zeros((2 * n, n))
            for _ in range(substeps):
                Phi, Gamma = A @ Phi, A @ Gamma + B
            phis.append(Phi)
            gammas.append(Gamma)
        self.Phi, self.Gamma = np.array(phis), np.array(gammas)  # (P, 2n, 2n), (P, 2n, n)
        self.task = np.array(tasks)  # (P, n, n)
        self.null = np.eye(n) - self.task  # N = I - J# J

    def matrices(self, gains: Gains) -> np.ndarray:
        """The one-control-step error transitions (P, 2n, 2n) of the module docstring."""
        KP = gains.kp * self.task + gains.kq * self.null
        KD = gains.kd * self.task + gains.kn * self.null
        return self.Phi - self.Gamma @ np.concatenate([KP, KD], axis=-1)

    def radius(self, gains: Gains) -> float:
        """The largest spectral radius over the postures."""
        return float(np.max(np.abs(np.linalg.eigvals(self.matrices(gains)))))


def loop_matrix(arm: Robot, q: np.ndarray, gains: Gains, dt: float, substeps: int) -> np.ndarray:
    """The one-control-step error transition (2n, 2n) of the linearised loop at posture q."""
    return SampledLoop(arm, q, dt, substeps).matrices(gains)[0]


def spectral_radius(arm: Robot, qs: np.ndarray, gains: Gains, dt: float, substeps: int) -> float:
    """The largest spectral radius of :func:`loop_matrix` over the postures qs (K, n) or (n,)."""
    return SampledLoop(arm, qs, dt, substeps).radius(gains)
