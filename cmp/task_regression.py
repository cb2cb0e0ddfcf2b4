"""Regression from task parameters to many outputs, with a predictive standard deviation: the
statistics of :mod:`cmp.generalisation` (Gaussian process regression, as in [Denisa2016]_, and
locally weighted regression), in numpy.

Both models see the same data: inputs X (n, p) standardised per column (columns with no spread
are *fixed*: a query must match them), outputs Y (n, q) each divided by the spread of its residual
after a least-squares fit of a linear function of the standardised inputs (1, x) (outputs that
function already explains exactly, such as the weights of a DMP that is affine in its target, are
predicted by it, with zero spread). A query farther from every stored input than ``max_distance``
times the inputs' spread (:meth:`Regressor.distance`) is refused (ParameterError) unless
``extrapolate=True``: the prediction there would be the linear part's extrapolation, its spread
the model's guess.

- :class:`GaussianProcess`: y_j(x) = h(x)^T beta_j + s_j f_j(x), f_j ~ GP(0, k) with one ARD
  kernel k (squared exponential or Matern 5/2) and noise shared by all outputs, h(x) = (1, x) with
  a vague prior on beta (Rasmussen & Williams 2006, Sec. 2.7, Eqs. 2.41-2.45); the length scales,
  amplitude and noise maximise the marginal likelihood (Eq. 2.45, summed over outputs) by
  Nelder-Mead from fixed starts (deterministic).
- :class:`LocallyWeighted`: a linear fit of (1, x) per query with Gaussian weights of bandwidth h,
  h chosen by leave-one-out error; its spread is that error times the norm of the fit's row of
  its hat matrix (larger where it extrapolates).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from cmp.errors import ParameterError
from cmp.nelder_mead import nelder_mead

MIN_ROWS = 3
"""[-], the fewest samples either model is fitted to: with fewer there is no spread to learn from."""


@dataclass(frozen=True)
class RegressorParams:
    method: Literal["gp", "lwr"] = "gp"  # the default, chosen by cmp-lab reproduce's comparison (README)
    kernel: Literal["se", "matern52"] = "se"  # GP: ARD squared exponential or Matern 5/2
    restarts: int = 3  # [-], GP: Nelder-Mead starts (length scales 0.5, 1, 2 x the inputs' spread, ...)
    max_distance: float = 1.0  # [std of the inputs], a query farther from every sample is refused

    def __post_init__(self) -> None:
        if self.method not in ("gp", "lwr"):
            raise ParameterError(f"method must be 'gp' or 'lwr', got {self.method!r}")
        if self.kernel not in ("se", "matern52"):
            raise ParameterError(f"kernel must be 'se' or 'matern52', got {self.kernel!r}")
        if not 1 <= self.restarts <= 20:
            raise ParameterError(f"restarts must be in [1, 20], got {self.restarts!r}")
        if not (np.isfinite(self.max_distance) and self.max_distance > 0):
            raise ParameterError(f"max_distance must be positive, got {self.max_distance!r}")


class Regressor:
    """The standardisation and linear part both models share; :meth:`predict` is theirs."""

    def __init__(self, X: np.ndarray, Y: np.ndarray, params: RegressorParams):
        X, Y = np.array(X, float), np.array(Y, float)
        if X.ndim != 2 or Y.ndim != 2 or len(X) != len(Y):
            raise ParameterError(f"X must be (n, p) and Y (n, q) with the same n, got {X.shape} and {Y.shape}")
        if len(X) < MIN_ROWS:
            raise ParameterError(f"generalisation needs at least {MIN_ROWS} samples, got {len(X)}")
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
            raise ParameterError("samples must be finite")
        self.params, self.n = params, len(X)
        self.mu, sd = X.mean(axis=0), X.std(axis=0)
        self.fixed = sd <= 1e-9 * (1.0 + np.abs(self.mu))  # inputs every sample shares
        self.sd = np.where(self.fixed, 1.0, sd)
        self.X = self._standardise(X)
        self.linear = self.n >= self.X.shape[1] + 3  # (1, x) with residuals to spare, else (1)
        self.H = self._basis(self.X)
        beta, *_ = np.linalg.lstsq(self.H, Y, rcond=None)
        resid = Y - self.H @ beta
        dof = max(self.n - self.H.shape[1], 1)
        s = np.sqrt((resid**2).sum(axis=0) / dof)
        scale = np.maximum(np.abs(Y).max(axis=0), 1e-300)
        self.exact = s <= 1e-9 * scale  # outputs the linear part explains exactly
        self.beta_exact = beta[:, self.exact]
        self.s = s[~self.exact]  # (q',) the residual spread of the others
        self.Z = Y[:, ~self.exact] / self.s
        self.q = Y.shape[1]

    def _standardise(self, X: np.ndarray) -> np.ndarray:
        return ((X - self.mu) / self.sd)[:, ~self.fixed]

    def _basis(self, Xs: np.ndarray) -> np.ndarray:
        """h(x) = (1, x) when there are enough samples to fit it with residuals to spare, else (1)."""
        return np.hstack([np.ones((len(Xs), 1)), Xs]) if self.linear else np.ones((len(Xs), 1))

    def _query(self, Xq: np.ndarray) -> np.ndarray:
        Xq = np.atleast_2d(np.asarray(Xq, float))
        if Xq.shape[1] != len(self.mu):
            raise ParameterError(f"a query has {len(self.mu)} numbers, got {Xq.shape[1]}")
        if not np.all(np.isfinite(Xq)):
            raise ParameterError(f"a query must be finite, got {Xq.tolist()}")
        off = np.abs(Xq[:, self.fixed] - self.mu[self.fixed]) > 1e-6 * (1.0 + np.abs(self.mu[self.fixed]))
        if np.any(off):
            cols = np.flatnonzero(self.fixed)[np.any(off, axis=0)].tolist()
            raise ParameterError(
                f"every stored sample has the same value of query input(s) {cols} ({self.mu[cols].tolist()}): "
                "the database cannot generalise across them"
            )
        return self._standardise(Xq)

    def distance(self, Xq: np.ndarray) -> np.ndarray:
        """Distance of each query to its nearest sample, every input in units of the samples' own
        spread (its standard deviation over them), (k,). The same for both models: how far a query
        is from what the database has seen, in the database's own terms."""
        d = self._query(Xq)[:, None, :] - self.X[None]
        return np.sqrt((d**2).sum(axis=2)).min(axis=1)

    def predict(self, Xq: np.ndarray, extrapolate: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Mean and standard deviation of the outputs at the queries Xq (k, p): both (k, q).

        Raises ParameterError for a query that is not finite, differs in a fixed input, or (unless
        ``extrapolate``) lies farther than ``max_distance`` (in the inputs' spread) from every sample.
        """
        Xs = self._query(Xq)
        if not extrapolate:
            d = self.distance(Xq)
            if np.any(d > self.params.max_distance):
                k = int(np.argmax(d))
                raise ParameterError(
                    f"query {np.atleast_2d(Xq)[k].tolist()} is {d[k]:.2f} standard deviations of the stored queries "
                    f"from the nearest one (more than {self.params.max_distance:g}): too far outside the database "
                    "to generalise"
                )
        m, v = self._latent(Xs)  # (k, q'), (k, q') per unit scale
        mean, std = np.empty((len(Xs), self.q)), np.zeros((len(Xs), self.q))
        mean[:, self.exact] = self._basis(Xs) @ self.beta_exact
        mean[:, ~self.exact] = m * self.s
        std[:, ~self.exact] = np.sqrt(np.maximum(v, 0.0)) * self.s
        return mean, std

    def _latent(self, Xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError


def _correlation(r2: np.ndarray, kernel: str) -> np.ndarray:
    if kernel == "se":
        return np.exp(-0.5 * r2)
    r = np.sqrt(5.0 * r2)
    return (1.0 + r + r * r / 3.0) * np.exp(-r)  # Matern 5/2


def _scaled_sq(A: np.ndarray, B: np.ndarray, ell: np.ndarray) -> np.ndarray:
    a, b = A / ell, B / ell
    return np.maximum((a * a).sum(1)[:, None] + (b * b).sum(1)[None] - 2.0 * a @ b.T, 0.0)


LOG_BOUNDS = {"ell": (np.log(0.05), np.log(20.0)), "sf": (np.log(1e-2), np.log(10.0)), "sn": (np.log(1e-4), 0.0)}


class GaussianProcess(Regressor):
    """GP regression with a linear mean of vague prior (module docstring); hyper-parameters by
    marginal likelihood: ``ell`` (p',) [std units], ``sf`` (amplitude), ``sn`` (noise), both in units
    of the outputs' residual spread."""

    def __init__(self, X: np.ndarray, Y: np.ndarray, params: RegressorParams | None = None):
        super().__init__(X, Y, params or RegressorParams())
        p = self.X.shape[1]
        lo = np.r_[[LOG_BOUNDS["ell"][0]] * p, LOG_BOUNDS["sf"][0], LOG_BOUNDS["sn"][0]]
        hi = np.r_[[LOG_BOUNDS["ell"][1]] * p, LOG_BOUNDS["sf"][1], LOG_BOUNDS["sn"][1]]
        best = None
        for start in range(self.params.restarts):
            theta0 = np.r_[[np.log(0.5 * 2.0**start)] * p, 0.0, np.log(0.1)]
            theta, f = nelder_mead(
                lambda t: self._nll(np.clip(t, lo, hi)) + 1e3 * np.sum((t - np.clip(t, lo, hi)) ** 2), theta0
            )
            if best is None or f < best[1]:
                best = (np.clip(theta, lo, hi), f)
        assert best is not None
        self.theta, self.nll = best
        self._factor(self.theta)

    @property
    def ell(self) -> np.ndarray:
        return np.exp(self.theta[:-2])

    def _gram(self, theta: np.ndarray) -> np.ndarray:
        ell, sf2, sn2 = np.exp(theta[:-2]), np.exp(2 * theta[-2]), np.exp(2 * theta[-1])
        K = sf2 * _correlation(_scaled_sq(self.X, self.X, ell), self.params.kernel)
        return K + (sn2 + 1e-10 * sf2) * np.eye(self.n)

    def _nll(self, theta: np.ndarray) -> float:
        """Minus Eq. (2.45) of Rasmussen & Williams, summed over the q' outputs (constant dropped)."""
        try:
            L = np.linalg.cholesky(self._gram(theta))
        except np.linalg.LinAlgError:
            return 1e30
        Z, H = self.Z, self.H
        LiZ, LiH = _tri_solve(L, Z), _tri_solve(L, H)
        A = LiH.T @ LiH  # H^T K^-1 H
        b = LiH.T @ LiZ  # H^T K^-1 Z
        LA = np.linalg.cholesky(A + 1e-12 * np.trace(A) * np.eye(len(A)))
        quad = np.sum(LiZ * LiZ) - np.sum(_tri_solve(LA, b) ** 2)  # z^T K^-1 z - z^T C z, Eq. (2.45)
        logdet = 2 * np.log(np.diag(L)).sum() + 2 * np.log(np.diag(LA)).sum()
        return 0.5 * quad + 0.5 * Z.shape[1] * logdet

    def _factor(self, theta: np.ndarray) -> None:
        """Everything a prediction reuses: Eqs. (2.41)-(2.42) of Rasmussen & Williams."""
        self.L = np.linalg.cholesky(self._gram(theta))
        Ki = _chol_inverse(self.L)
        A = self.H.T @ Ki @ self.H
        self.Ainv = np.linalg.inv(A + 1e-12 * np.trace(A) * np.eye(len(A)))
        self.beta = self.Ainv @ self.H.T @ Ki @ self.Z  # beta bar, Eq. (2.42)
        self.alpha = Ki @ (self.Z - self.H @ self.beta)
        self.KiH = Ki @ self.H
        self.Ki = Ki

    def _latent(self, Xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ell, sf2 = self.ell, np.exp(2 * self.theta[-2])
        ks = sf2 * _correlation(_scaled_sq(Xs, self.X, ell), self.params.kernel)  # (k, n)
        hs = self._basis(Xs)
        mean = hs @ self.beta + ks @ self.alpha  # Eq. (2.41)
        R = hs - ks @ self.KiH
        var = sf2 - np.einsum("ij,jk,ik->i", ks, self.Ki, ks) + np.einsum("ij,jk,ik->i", R, self.Ainv, R)
        return mean, np.repeat(var[:, None], self.Z.shape[1], axis=1)


class LocallyWeighted(Regressor):
    """Locally weighted linear regression (module docstring): bandwidth ``h`` [std units]."""

    BANDWIDTHS = (0.25, 0.35, 0.5, 0.7, 1.0, 1.4, 2.0, 2.8, 4.0)

    def __init__(self, X: np.ndarray, Y: np.ndarray, params: RegressorParams | None = None):
        super().__init__(X, Y, params or RegressorParams(method="lwr"))
        scores = [self._loo(h) for h in self.BANDWIDTHS]
        i = int(np.argmin([s.mean() for s in scores]))
        self.h = self.BANDWIDTHS[i]
        self.sigma = np.sqrt(scores[i])  # (q',) leave-one-out RMS error per output [unit scale]

    def _solve(self, Xs: np.ndarray, h: float, leave_out: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The row L (k, n) of the hat matrix at each query: prediction = L @ Z."""
        w = np.exp(-0.5 * _scaled_sq(Xs, self.X, np.full(self.X.shape[1], h)))  # (k, n)
        if leave_out is not None:
            w[:, leave_out] = 0.0
        hs = self._basis(Xs)
        out = np.empty((len(Xs), self.n))
        for i in range(len(Xs)):
            HW = self.H.T * w[i]  # (m, n)
            G = HW @ self.H
            G += 1e-8 * (np.trace(G) + 1e-300) * np.eye(len(G))
            out[i] = hs[i] @ np.linalg.solve(G, HW)
        return out, w

    def _loo(self, h: float) -> np.ndarray:
        err = np.empty_like(self.Z)
        for i in range(self.n):
            L, _ = self._solve(self.X[i : i + 1], h, leave_out=i)
            err[i] = L[0] @ self.Z - self.Z[i]
        return (err**2).mean(axis=0)

    def _latent(self, Xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        L, _ = self._solve(Xs, self.h)
        leverage = (L * L).sum(axis=1)  # ||L||^2: 1 at a lone sample, more where the fit extrapolates
        return L @ self.Z, leverage[:, None] * self.sigma[None] ** 2


def fit_regressor(X: np.ndarray, Y: np.ndarray, params: RegressorParams | None = None) -> Regressor:
    """The model ``params.method`` names, fitted to inputs X (n, p) and outputs Y (n, q)."""
    params = params or RegressorParams()
    return GaussianProcess(X, Y, params) if params.method == "gp" else LocallyWeighted(X, Y, params)


def _tri_solve(L: np.ndarray, B: np.ndarray) -> np.ndarray:
    return np.linalg.solve(L, B)  # L is triangular; numpy has no triangular solve, and n is small


def _chol_inverse(L: np.ndarray) -> np.ndarray:
    Li = np.linalg.inv(L)
    return Li.T @ Li


__all__ = [
    "MIN_ROWS",
    "GaussianProcess",
    "LocallyWeighted",
    "Regressor",
    "RegressorParams",
    "fit_regressor",
]
