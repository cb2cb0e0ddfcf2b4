"""The low-gain task-space controller of Eq. (8) and the high-gain feedback baseline.

    tau = J# (Kp (y_d - y) + Kd (y_d' - y') + Ki (y_d'' - y'')) - N Kn q' + tau_f(phi)   Eq. (8)

J# = J^T (J J^T)^-1 is the right pseudo-inverse of the 2 x n task Jacobian and N = I - J# J
projects onto its null space. The paper writes "+ N Kn q'" with Kn left unspecified; here
Kn >= 0 and the sign is explicit, so the null-space term always damps self-motion.
Gains are scalars (isotropic gain matrices), as the paper gives no direction preference.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from cmp.params import bounded, check_bounds


@dataclass(frozen=True)
class Gains:
    """Feedback gains of Eq. (8); the defaults are the lab's low, compliant gains."""

    kp: float = bounded(100.0, 0.0, 1e7, "N/m", "task stiffness, Eq. (8)", slider=(0.0, 1000.0))
    kd: float = bounded(20.0, 0.0, 1e7, "N s/m", "task damping, Eq. (8)", slider=(0.0, 200.0))
    ki: float = bounded(0.0, 0.0, 1e7, "N s^2/m", "task acceleration gain, Eq. (8); off by default", slider=(0.0, 5.0))
    kn: float = bounded(0.5, 0.0, 1e7, "N m s/rad", "null-space damping, Eq. (8)", slider=(0.0, 50.0))
    kq: float = bounded(0.0, 0.0, 1e7, "N m/rad", "null-space stiffness towards the joint path", slider=(0.0, 500.0))

    def __post_init__(self) -> None:
        check_bounds(self, "gain ")

    def scaled(self, factor: float) -> Gains:
        """Gains with kp x factor^2 and kd x factor: the same damping ratio, a stiffer loop."""
        return Gains(self.kp * factor**2, self.kd * factor, self.ki, self.kn * factor)


class BatchGains(NamedTuple):
    """Gains of B controllers at once, each a (B, 1) array (duck-types :class:`Gains`)."""

    kp: np.ndarray
    kd: np.ndarray
    ki: np.ndarray
    kn: np.ndarray
    has_ki: bool = False  # any Ki > 0 (spares the hot loop a reduction per step)

    @classmethod
    def stack(cls, gains: Sequence[Gains]) -> BatchGains:
        kp, kd, ki, kn = (np.array([getattr(g, f) for g in gains], float)[:, None] for f in ("kp", "kd", "ki", "kn"))
        return cls(kp, kd, ki, kn, bool(np.any(ki)))


def pseudo_inverse(J: np.ndarray) -> np.ndarray:
    """Right pseudo-inverse J^T (J J^T)^-1 of full-rank 2 x n Jacobians, by the 2x2 closed form.

    Args:
        J: shape (..., 2, n). Returns shape (..., n, 2).
    """
    Jt = np.swapaxes(J, -1, -2)
    A = J @ Jt  # J J^T, (..., 2, 2), symmetric
    a, b, d = A[..., 0, 0], A[..., 0, 1], A[..., 1, 1]
    det = np.maximum(a * d - b * b, 1e-12)  # near a singularity: regularise, never divide by 0
    adj = np.empty_like(A)  # the 2x2 inverse in closed form: adjugate / determinant
    adj[..., 0, 0], adj[..., 1, 1] = d, a
    adj[..., 0, 1] = adj[..., 1, 0] = -b
    return Jt @ (adj / det[..., None, None])


def null_space_projector(J: np.ndarray, J_pinv: np.ndarray) -> np.ndarray:
    """N = I - J# J, shape (..., n, n)."""
    return _eye(J.shape[-1]) - J_pinv @ J


@functools.lru_cache(maxsize=16)
def _eye(n: int) -> np.ndarray:
    eye = np.eye(n)
    eye.setflags(write=False)
    return eye


def _mv(M: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Matrix-vector product over leading batch axes: (..., i, j) x (..., j) -> (..., i)."""
    return (M @ x[..., None])[..., 0]


def control_and_learning_errors(
    J: np.ndarray,
    e: np.ndarray,
    e_d: np.ndarray,
    e_dd: np.ndarray,
    v: np.ndarray,
    yd: np.ndarray,
    tau_f: np.ndarray,
    gains: Gains | BatchGains,
    alpha_t: float,
    beta_t: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (8) and Eq. (10) of a batch at once, with one product through the pseudo-inverse.

    Algebraically equal to :func:`control_law` and :func:`cmp.torque_primitive.learning_error`:
    with N = I - J# J and y' = J q', the null-space term is -N Kn q' = -Kn q' + J# (Kn y'), so

        tau = J# (Kp e + Kd e' + Ki e'' + Kn y') - Kn q' + tau_f            Eq. (8)
        e_learn = J# (alpha_t e + beta_t e')                                 Eq. (10)

    and both J# products are one 2x2 solve with J J^T (closed form) and one product with J^T.
    The hot loop of :func:`cmp.simulation.execute_batch` uses this form; a test checks it
    against the two separate functions.

    Shapes: J (B, 2, n); e, e_d, e_dd, yd (B, 2); v, tau_f (B, n); gains scalars or (B, 1).
    Returns tau (B, n) [N m] and e_learn (B, n).
    """
    rhs = np.empty(e.shape + (2,))  # (B, 2, 2): the two right-hand sides side by side
    rhs[..., 0] = gains.kp * e + gains.kd * e_d + gains.kn * yd
    if _has_ki(gains):
        rhs[..., 0] += gains.ki * e_dd
    rhs[..., 1] = alpha_t * e + beta_t * e_d
    Jt = np.swapaxes(J, -1, -2)
    A = J @ Jt
    # (J J^T)^-1 = adj(A) / det(A), with the adjugate of the symmetric 2x2 as [[d, -b], [-b, a]]
    adj = A[..., ::-1, ::-1] * _ADJ_SIGN
    det = np.maximum(A[..., 0, 0] * A[..., 1, 1] - A[..., 0, 1] ** 2, 1e-12)  # as in pseudo_inverse
    out = Jt @ (adj @ rhs / det[..., None, None])  # J# [task, learning], (B, n, 2)
    return out[..., 0] - gains.kn * v + tau_f, out[..., 1]  # Eq. (8), Eq. (10)


_ADJ_SIGN = np.array([[1.0, -1.0], [-1.0, 1.0]])


def _has_ki(gains: Gains | BatchGains) -> bool:
    return bool(gains.ki) if isinstance(gains, Gains) else gains.has_ki


def control_law(J_pinv, N, e, e_d, e_dd, v, tau_f, gains: Gains | BatchGains) -> np.ndarray:
    """Eq. (8) for task errors e = y_d - y, e_d = y_d' - y', e_dd = y_d'' - y''.

    Args:
        J_pinv: J#, shape (..., n, 2). N: null-space projector, shape (..., n, n).
        e, e_d, e_dd: task errors, (..., 2). v: joint velocities q' [rad/s], (..., n).
        tau_f: feed-forward TP torques [N m], (..., n).
        gains: scalars, or (B, 1) arrays for a batch of B controllers.

    Returns:
        Joint torques [N m], shape (..., n).
    """
    task = gains.kp * e + gains.kd * e_d
    if np.any(gains.ki):
        task = task + gains.ki * e_dd
    return _mv(J_pinv, task) - _mv(N, gains.kn * v) + tau_f  # Eq. (8)
