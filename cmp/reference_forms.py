"""Eqs. (8) and (10) written literally, term by term, with J# and N formed explicitly.

The simulation runs the fused, algebraically equal form
:func:`cmp.controller.control_and_learning_errors` (one 2x2 solve per step, N never formed);
these are the readable references that tests hold it to, and that a reader can check against
the paper line by line.
"""

from __future__ import annotations

import numpy as np

from cmp.controller import BatchGains, Gains


def pseudo_inverse(J: np.ndarray) -> np.ndarray:
    """Right pseudo-inverse J^T (J J^T)^-1 of full-rank d x n Jacobians: for d = 2 by the 2x2
    closed form, for d = 3 by an explicit inverse of J J^T.

    Near a singularity the 2x2 determinant is bounded below by 1e-12 (as in the fused form), so
    J# stays finite. Args: J (..., d, n). Returns (..., n, d).
    """
    Jt = np.swapaxes(J, -1, -2)
    if J.shape[-2] != 2:
        return Jt @ np.linalg.inv(J @ Jt)
    A = J @ Jt  # J J^T, (..., 2, 2), symmetric
    a, b, d = A[..., 0, 0], A[..., 0, 1], A[..., 1, 1]
    det = np.maximum(a * d - b * b, 1e-12)
    adj = np.empty_like(A)  # the 2x2 inverse in closed form: adjugate / determinant
    adj[..., 0, 0], adj[..., 1, 1] = d, a
    adj[..., 0, 1] = adj[..., 1, 0] = -b
    return Jt @ (adj / det[..., None, None])


def null_space_projector(J: np.ndarray, J_pinv: np.ndarray) -> np.ndarray:
    """N = I - J# J, shape (..., n, n)."""
    return np.eye(J.shape[-1]) - J_pinv @ J


def _mv(M: np.ndarray, x: np.ndarray) -> np.ndarray:
    return (M @ x[..., None])[..., 0]


def control_law(J_pinv, N, e, e_d, e_dd, dq, dv, tau_f, gains: Gains | BatchGains) -> np.ndarray:
    """Eq. (8) with the null-space posture term of :mod:`cmp.controller`:

        tau = J# (Kp e + Kd e' + Ki e'') + N (Kq (q_d - q) + Kn (q_d' - q')) + tau_f

    Args:
        J_pinv: J#, (..., n, 2). N: null-space projector, (..., n, n).
        e, e_d, e_dd: task errors y_d - y and their derivatives, (..., 2).
        dq, dv: joint-path errors q_d - q, q_d' - q', (..., n) (no path: 0 and -q').
        tau_f: feed-forward TP torques [N m], (..., n). gains: scalars or (B, 1) arrays.
    """
    task = gains.kp * e + gains.kd * e_d + gains.ki * e_dd
    return _mv(J_pinv, task) + _mv(N, gains.kq * dq + gains.kn * dv) + tau_f  # Eq. (8)


def learning_error(J_pinv, e, e_d, alpha_t: float, beta_t: float, N=None, dq=None, dv=None) -> np.ndarray:
    """Eq. (10), e_learn = J# (alpha_t e + beta_t e'), plus N (alpha_t (q_d - q) + beta_t (q_d' - q'))
    when N, dq and dv are given (the TP also learns the null space, departure)."""
    out = _mv(J_pinv, alpha_t * e + beta_t * e_d)  # Eq. (10)
    if N is not None:
        out = out + _mv(N, alpha_t * dq + beta_t * dv)
    return out


def inverse_learning_error(tau, tau_f, M, v_d, v_d_next, v, v_next, dt: float) -> np.ndarray:
    """The default learning error (:mod:`cmp.torque_primitive`, departure 1), literally: the
    feedback share of Eq. (8) plus the model's inertia times the step's mean acceleration error,

        e_k = (tau_k - tau_f,k) + M(q_d,k) ((q_d,k+1' - q_d,k') - (q_k+1' - q_k')) / dt

    Args: tau, tau_f (..., n) [N m]; M (..., n, n) [kg m^2]; v_d, v_d_next, v, v_next (..., n)
    [rad/s], the desired and measured joint speeds at the step's start and end; dt [s].
    """
    acceleration_error = ((v_d_next - v_d) - (v_next - v)) / dt
    return tau - tau_f + _mv(M, acceleration_error)
