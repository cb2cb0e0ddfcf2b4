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
    This is :class:`BatchController` made for one call.
    """
    B, d, n = J.shape
    control = BatchController(gains, B, d, n, alpha_t, beta_t, null_learning, eq10)
    control.J[:] = J
    control.errors[0], control.errors[1], control.joint_errors[0], control.joint_errors[1] = e, e_d, dq, dv
    tau, e_learn = control(e_dd, tau_f)
    return tau.copy(), None if e_learn is None else e_learn.copy()


class BatchController:
    """:func:`control_and_learning_errors` for a batch of B arms, step after step, with the gains
    broadcast and every intermediate array made once: each operation writes into its own buffer,
    and the two terms of each gain pair are one operation on stacked arrays. The operations are the
    same, on the same numbers, so the torques are the same to the last bit. A step of 4 arms costs
    12 µs against 14.5 µs with a new array for every intermediate; most of either is numpy's
    overhead per call on arrays of a few numbers.

    A step writes the task Jacobians into :attr:`J` (B, d, n), the task errors (e, e') into
    :attr:`errors` (2, B, d) and the joint errors (q_d - q, q_d' - q') into :attr:`joint_errors`
    (2, B, n), then calls the controller. The torques and learning errors it returns are its own
    buffers, valid until the next call.
    """

    def __init__(
        self,
        gains: Gains | BatchGains,
        B: int,
        d: int,
        n: int,
        alpha_t: float,
        beta_t: float,
        null_learning: tuple[np.ndarray | float, np.ndarray | float] | None,
        eq10: bool = True,
    ):
        def pair(shape: tuple[int, int], a: float | np.ndarray, b: float | np.ndarray) -> np.ndarray:
            return np.stack([np.broadcast_to(np.asarray(x, float), shape) for x in (a, b)])

        self._args = (gains, alpha_t, beta_t, null_learning, eq10)
        self.kp_kd = pair((B, d), gains.kp, gains.kd)
        self.kq_kn = pair((B, n), gains.kq, gains.kn)
        self.ki = np.array(np.broadcast_to(np.asarray(gains.ki, float), (B, d)))
        self.has_ki, self.eq10 = _has_ki(gains), eq10
        self.rates = pair((B, d), alpha_t, beta_t)
        self.null = None if null_learning is None or not eq10 else pair((B, n), *null_learning)
        self.J = np.zeros((B, d, n))
        self.errors, self.joint_errors = np.zeros((2, B, d)), np.zeros((2, B, n))
        self._Jt = self.J.swapaxes(-1, -2)
        self._terms, self._joint_terms = np.zeros((2, B, d)), np.zeros((2, B, n))
        self._term_pair, self._joint_term_pair = tuple(self._terms), tuple(self._joint_terms)  # views of each
        self._x, self._x_t, self._r = np.zeros((B, n)), np.zeros((B, n)), np.zeros((B, d))
        self._Jx = np.zeros((B, d, 1))
        self._rhs = np.zeros((B, d, 2))  # both right-hand sides; the second stays 0 without Eq. (10)
        self._A = np.zeros((B, d, d))
        self._adj, self._A_rev = np.zeros((B, d, d)), self._A[..., ::-1, ::-1]
        self._det, self._sq = np.zeros(B), np.zeros(B)
        self._w, self._out = np.zeros((B, d, 2)), np.zeros((B, n, 2))
        self._tau, self._e_learn = np.zeros((B, n)), np.zeros((B, n))

    def keep(self, keep: np.ndarray) -> BatchController:
        """The controller of the arms where ``keep`` is True."""
        gains, alpha_t, beta_t, null_learning, eq10 = self._args
        if isinstance(gains, BatchGains):
            g = gains
            gains = BatchGains(g.kp[keep], g.kd[keep], g.ki[keep], g.kn[keep], g.kq[keep], g.has_ki)
        if null_learning is not None:
            rate, null_rate = (np.asarray(r)[keep] if np.ndim(r) else r for r in null_learning)
            null_learning = (rate, null_rate)
        B = int(np.count_nonzero(keep))
        return BatchController(gains, B, self.J.shape[1], self.J.shape[2], alpha_t, beta_t, null_learning, eq10)

    def __call__(self, e_dd: np.ndarray, tau_f: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Eqs. (8) and (10) at the Jacobians and errors written: tau (B, n) and e_learn (B, n) or None.
        e_dd (B, d) is read only with Ki > 0; tau_f (B, n) is the TP's torque."""
        mul, add, matmul = np.multiply, np.add, np.matmul
        J, rhs = self.J, self._rhs
        (t0, t1), (j0, j1) = self._term_pair, self._joint_term_pair
        mul(self.kq_kn, self.joint_errors, out=self._joint_terms)
        x = add(j0, j1, out=self._x)  # Kq (q_d - q) + Kn (q_d' - q')
        mul(self.kp_kd, self.errors, out=self._terms)
        r = add(t0, t1, out=self._r)  # Kp e + Kd e'
        np.subtract(r, matmul(J, x[..., None], out=self._Jx)[..., 0], out=rhs[..., 0])
        if self.has_ki:
            rhs[..., 0] += mul(self.ki, e_dd, out=t0)
        if self.eq10:
            mul(self.rates, self.errors, out=self._terms)
            add(t0, t1, out=rhs[..., 1])  # alpha_t e + beta_t e'
            if self.null is not None:
                mul(self.null, self.joint_errors, out=self._joint_terms)
                x_t = add(j0, j1, out=self._x_t)
                rhs[..., 1] -= matmul(J, x_t[..., None], out=self._Jx)[..., 0]
        A = matmul(J, self._Jt, out=self._A)
        if A.shape[-1] == 2:
            # (J J^T)^-1 = adj(A) / det(A), with the adjugate of the symmetric 2x2 as [[d, -b], [-b, a]]
            mul(self._A_rev, _ADJ_SIGN, out=self._adj)
            det = mul(A[..., 0, 0], A[..., 1, 1], out=self._det)
            np.subtract(det, np.square(A[..., 0, 1], out=self._sq), out=det)
            np.maximum(det, 1e-12, out=det)  # never divide by 0
            w = np.divide(matmul(self._adj, rhs, out=self._w), det[..., None, None], out=self._w)
        else:
            w = np.linalg.solve(A, rhs)
        out = matmul(self._Jt, w, out=self._out)  # J# [task, learning], (B, n, 2)
        tau = add(add(out[..., 0], x, out=self._tau), tau_f, out=self._tau)  # Eq. (8)
        if not self.eq10:
            return tau, None
        if self.null is not None:
            return tau, add(out[..., 1], self._x_t, out=self._e_learn)  # Eq. (10)
        self._e_learn[:] = out[..., 1]
        return tau, self._e_learn


_ADJ_SIGN = np.array([[1.0, -1.0], [-1.0, 1.0]])


def _has_ki(gains: Gains | BatchGains) -> bool:
    return bool(gains.ki) if isinstance(gains, Gains) else gains.has_ki
