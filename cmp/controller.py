"""The low-gain task-space controller of Eq. (8), with a posture in the null space.

    tau = J# (Kp (y_d - y) + Kd (y_d' - y') + Ki (y_d'' - y''))
          + N (Kq (q_d - q) + Kn (q_d' - q')) + tau_f(phi)                   Eq. (8), departure

J# = J^T (J J^T)^-1 is the right pseudo-inverse of the d x n task Jacobian (d = 2 for the planar
arm, 3 for a 3-D one) and N = I - J# J
projects onto its null space. The paper writes "+ N Kn q'" with Kn left unspecified: it only
damps self-motion, and under low gains the redundant arm then drifts through its null space
(the wrist ends a reach up to 2.4 rad from where it began). Here the null space tracks the joint
path q_d of :mod:`cmp.joint_path`, which realises y_d exactly and returns to the start posture,
with a stiffness Kq and a damping Kn. Without a joint path (``CMPParams.posture=None``) q_d' = 0
and Kq plays no role: the term is -N Kn q', the printed law with Kn >= 0 so that it damps.
Gains are scalars (isotropic gain matrices), as the paper gives no direction preference. The
literal forms of Eqs. (8) and (10), term by term, are in :mod:`cmp.reference_forms`.
"""

from __future__ import annotations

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
    kn: float = bounded(2.0, 0.0, 1e7, "N m s/rad", "null-space damping, Eq. (8)", slider=(0.0, 50.0))
    kq: float = bounded(20.0, 0.0, 1e7, "N m/rad", "null-space stiffness towards the joint path", slider=(0.0, 500.0))

    def __post_init__(self) -> None:
        check_bounds(self, "gain ")

    def scaled(self, factor: float) -> Gains:
        """The loop's bandwidth x factor at the same damping ratio: stiffnesses x factor^2, dampings x factor."""
        return Gains(self.kp * factor**2, self.kd * factor, self.ki, self.kn * factor, self.kq * factor**2)

    def times(self, factor: float) -> Gains:
        """Every gain x factor (the loop gain; a gain margin of 2 means times(2) is still stable)."""
        return Gains(self.kp * factor, self.kd * factor, self.ki * factor, self.kn * factor, self.kq * factor)


class BatchGains(NamedTuple):
    """Gains of B controllers at once, each a (B, 1) array (duck-types :class:`Gains`)."""

    kp: np.ndarray
    kd: np.ndarray
    ki: np.ndarray
    kn: np.ndarray
    kq: np.ndarray
    has_ki: bool = False  # any Ki > 0 (spares the hot loop a reduction per step)

    @classmethod
    def stack(cls, gains: Sequence[Gains]) -> BatchGains:
        kp, kd, ki, kn, kq = (
            np.array([getattr(g, f) for g in gains], float)[:, None] for f in ("kp", "kd", "ki", "kn", "kq")
        )
        return cls(kp, kd, ki, kn, kq, bool(np.any(ki)))


def control_and_learning_errors(
    J: np.ndarray,
    e: np.ndarray,
    e_d: np.ndarray,
    e_dd: np.ndarray,
    dq: np.ndarray,
    dv: np.ndarray,
    tau_f: np.ndarray,
    gains: Gains | BatchGains,
    alpha_t: float,
    beta_t: float,
    null_learning: tuple[np.ndarray | float, np.ndarray | float] | None,
    eq10: bool = True,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Eq. (8) and Eq. (10) of a batch at once, with one d x d solve through the pseudo-inverse.

    With N x = x - J# (J x) for any joint vector x, and x = Kq (q_d - q) + Kn (q_d' - q'),

        tau = J# (Kp e + Kd e' + Ki e'' - J x) + x + tau_f                   Eq. (8)
        e_learn = J# (alpha_t e + beta_t e' - J x_t) + x_t                   Eq. (10), extended

    where x_t = alpha_t (q_d - q) + beta_t (q_d' - q') when the TP also learns the null space
    (``learn_null_space``, departure) and e_learn = J# (alpha_t e + beta_t e') otherwise (the
    paper). Both J# products are one d x d solve with J J^T (for d = 2 in closed form, the
    adjugate) and one product with J^T; N is never formed. :mod:`cmp.reference_forms` has the literal forms, and
    a test checks this function against them.

    Shapes: J (B, d, n); e, e_d, e_dd (B, d); dq = q_d - q and dv = q_d' - q', tau_f (B, n);
    gains scalars or (B, 1). Without a joint path pass dq = 0 and dv = -q'.
    Returns tau (B, n) [N m] and e_learn (B, n), or None with ``eq10=False`` (a learning error of
    its own follows; tau is the same number either way, each column of the solve being its own).
    """
    x = gains.kq * dq + gains.kn * dv
    Jt = J.swapaxes(-1, -2)
    rhs = np.empty(e.shape + (2,)) if eq10 else np.zeros(e.shape + (2,))  # (B, 2, 2): both right-hand sides
    rhs[..., 0] = gains.kp * e + gains.kd * e_d - _mv(J, x)
    if _has_ki(gains):
        rhs[..., 0] += gains.ki * e_dd
    if eq10:
        rhs[..., 1] = alpha_t * e + beta_t * e_d
    if eq10 and null_learning is not None:
        x_t = null_learning[0] * dq + null_learning[1] * dv
        rhs[..., 1] -= _mv(J, x_t)
    A = J @ Jt
    if A.shape[-1] == 2:
        # (J J^T)^-1 = adj(A) / det(A), with the adjugate of the symmetric 2x2 as [[d, -b], [-b, a]]
        adj = A[..., ::-1, ::-1] * _ADJ_SIGN
        det = np.maximum(A[..., 0, 0] * A[..., 1, 1] - A[..., 0, 1] ** 2, 1e-12)  # never divide by 0
        out = Jt @ (adj @ rhs / det[..., None, None])  # J# [task, learning], (B, n, 2)
    else:
        out = Jt @ np.linalg.solve(A, rhs)
    tau = out[..., 0] + x + tau_f  # Eq. (8)
    if not eq10:
        return tau, None
    return tau, out[..., 1] + x_t if null_learning is not None else out[..., 1]  # Eq. (10)


def _mv(M: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Matrix-vector product over leading batch axes: (..., i, j) x (..., j) -> (..., i)."""
    return (M @ x[..., None])[..., 0]


_ADJ_SIGN = np.array([[1.0, -1.0], [-1.0, 1.0]])


def _has_ki(gains: Gains | BatchGains) -> bool:
    return bool(gains.ki) if isinstance(gains, Gains) else gains.has_ki
