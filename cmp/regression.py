"""Recursive regression with a forgetting factor, Eqs. (5)-(7) of [Petric2014]_.

Every kernel i keeps its own weight w_i and scalar covariance P_i. One sample with kernel
activations psi and error e updates them by

    P_i <- (P_i - P_i^2 / (lambda / psi_i + P_i)) / lambda            Eq. (6), corrected
    w_i <- w_i + psi_i P_i e                                           Eq. (5)

The printed Eq. (6) lacks the "+" in its denominator, P_i^2 / ((lambda / psi_i) P_i); read
literally it gives P_i (1 - psi_i / lambda) / lambda, which turns negative as soon as
psi_i > lambda and makes the regression diverge. The form used here is the standard
recursive least-squares covariance update of the cited source (Schaal & Atkeson's receptive
field regression, used for periodic DMPs by Gams et al.), which the misprint abbreviates.

For the DMP the error is e_i = f_t - w_i (Eq. 7), a regression of the target f_t. For the
torque primitive the error is the feedback signal of Eq. (10), the same for all kernels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cmp.params import bounded, check_bounds


def covariance_update(P: np.ndarray, psi: np.ndarray, lam: float) -> np.ndarray:
    """Eq. (6) in its standard (corrected) form; returns the new covariances, shape (N,).

    (P - P^2 / (lambda / psi + P)) / lambda is computed as the algebraically equal
    P / (lambda + psi P), which never divides by psi: far from its centre a kernel's
    activation underflows to exactly 0, and the update must then only forget (P / lambda).
    """
    return P / (lam + psi * P)  # Eq. (6)


def weight_update(w: np.ndarray, psi: np.ndarray, P: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Eq. (5): w_i + psi_i P_i e.

    Args:
        w: weights, shape (N, D).
        psi: activations, shape (N,).
        P: covariances after Eq. (6), shape (N,).
        e: error, shape (D,) (shared by all kernels, Eq. 10) or (N, D) (per kernel, Eq. 7).
    """
    return w + (psi * P)[:, None] * e  # Eq. (5)


def regression_error(f_t: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Eq. (7): e_i = f_t - w_i, shape (N, D) for a target f_t of shape (D,)."""
    return f_t[None, :] - w  # Eq. (7)


def discounted_cumsum(x0: np.ndarray, x_seq: np.ndarray, lam: float) -> np.ndarray:
    """s_k = lam s_{k-1} + x_k from s_{-1} = x0, for every k at once: shape (K, ...).

    Computed as lam^k (x0 lam + sum_{j<=k} lam^-j x_j) with a cumulative sum, in chunks short
    enough that lam^-j stays far from overflow.
    """
    out = np.empty_like(x_seq, dtype=float)
    chunk = len(x_seq) if lam == 1.0 else max(1, int(300.0 / -np.log(lam)))
    s = np.asarray(x0, float)
    for start in range(0, len(x_seq), chunk):
        x = x_seq[start : start + chunk]
        scale = lam ** np.arange(1, len(x) + 1, dtype=float).reshape((-1,) + (1,) * (x.ndim - 1))
        out[start : start + len(x)] = scale * (s + np.cumsum(x / scale, axis=0))
        s = out[start + len(x) - 1]
    return out


def covariance_sequence(P0: np.ndarray, psi_seq: np.ndarray, lam: float) -> np.ndarray:
    """Covariances after each of K samples, shape (K, N): K applications of Eq. (6) at once.

    Eq. (6) is linear in the information R = 1/P: R <- lam R + psi. The sequence depends on
    the activations only, never on the data, so a whole execution's updates can be applied
    as one matrix product (see :func:`accumulate_errors`).
    """
    return 1.0 / discounted_cumsum(1.0 / np.asarray(P0, float), psi_seq, lam)  # Eq. (6)


def accumulate_errors(psi_seq: np.ndarray, P_seq: np.ndarray, e_seq: np.ndarray) -> np.ndarray:
    """Sum of the Eq. (5) increments of K samples whose error does not depend on w.

    Equal to applying :func:`weight_update` sample by sample when e is shared by all kernels
    (the torque primitive, Eq. 10). Shapes: psi_seq and P_seq (K, N), e_seq (K, D) -> (N, D).
    """
    return (psi_seq * P_seq).T @ e_seq


@dataclass(frozen=True)
class RegressionParams:
    """Initial state and forgetting factor of the recursive regression."""

    lam: float = bounded(0.995, 0.5, 1.0, "", "forgetting factor lambda, Eq. (6)")
    P0: float = bounded(1.0, 0.0, 1e6, "", "initial covariance P_i, Sec. 2", lo_open=True)
    w0: float = bounded(0.0, -1e6, 1e6, "", "initial weight w_i, Sec. 2")

    def __post_init__(self) -> None:
        check_bounds(self)


class RecursiveRegression:
    """Weights w (N, D) and covariances P (N,) of N kernels for D signals, Eqs. (5)-(7)."""

    def __init__(self, n_kernels: int, n_dof: int, params: RegressionParams | None = None):
        self.params = params or RegressionParams()
        self.w = np.full((n_kernels, n_dof), self.params.w0, dtype=float)
        self.P = np.full(n_kernels, self.params.P0, dtype=float)

    def update(self, psi: np.ndarray, e: np.ndarray) -> None:
        """One sample with a shared error e (D,), Eqs. (5)-(6)."""
        self.P = covariance_update(self.P, psi, self.params.lam)
        self.w = weight_update(self.w, psi, self.P, e)

    def update_many(self, psi_seq: np.ndarray, e_seq: np.ndarray, gain: float = 1.0) -> None:
        """K samples with shared errors e_seq (K, D), exactly as K calls of :meth:`update`
        (with ``gain`` != 1 the summed Eq. (5) increments are scaled by it)."""
        P_seq = covariance_sequence(self.P, psi_seq, self.params.lam)
        self.w = self.w + gain * accumulate_errors(psi_seq, P_seq, e_seq)
        self.P = P_seq[-1].copy()

    def fit_targets(self, psi_seq: np.ndarray, f_seq: np.ndarray, passes: int = 1) -> None:
        """``passes`` sweeps of :meth:`fit_target` over K samples, in closed form.

        With R = 1/P, Eqs. (5)-(7) give R <- lam R + psi and R w <- lam R w + psi f_t: both are
        discounted sums, so after the sweeps w = (lam^M R0 w0 + sum_k c_k psi_k f_k) /
        (lam^M R0 + sum_k c_k psi_k), M = passes K, where c_k sums lam^(age) of sample k over
        the sweeps. The same numbers as the loop, in one matrix product.

        Shapes: psi_seq (K, N), f_seq (K, D).
        """
        lam, K = self.params.lam, len(psi_seq)
        decay = lam ** (passes * K)
        c = lam ** np.arange(K - 1, -1, -1, dtype=float)  # lam^(K-1-k): age within the last sweep
        c *= passes if lam == 1.0 else (1.0 - decay) / (1.0 - lam**K)
        R0 = 1.0 / self.P
        R = decay * R0 + c @ psi_seq  # Eq. (6), summed
        S = decay * (R0[:, None] * self.w) + psi_seq.T @ (c[:, None] * f_seq)  # Eqs. (5), (7), summed
        self.w, self.P = S / R[:, None], 1.0 / R

    def fit_target(self, psi: np.ndarray, f_t: np.ndarray) -> None:
        """One sample regressing the target f_t (D,), Eqs. (5)-(7)."""
        self.P = covariance_update(self.P, psi, self.params.lam)
        self.w = weight_update(self.w, psi, self.P, regression_error(f_t, self.w))
