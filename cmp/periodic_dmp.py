"""Periodic Dynamic Movement Primitive, Eqs. (2)-(4) of [Petric2014]_, D DOFs in parallel.

    z' = Omega (alpha_z (beta_z (g - y) - z) + f(phi)),   y' = Omega z,   phi' = Omega   Eq. (2)

The forcing term f is the normalised kernel sum of Eq. (3); its weights are learned from one
demonstrated period with the recursive regression of Eqs. (5)-(7) on the target of Eq. (4).

Integration departs from a plain Euler step: between two samples the phase, hence f, is a known
function of time, and Eq. (2) is linear in (y, z); the rollout therefore uses the exact
discretisation of Eq. (2) with f interpolated linearly between samples (first-order hold),
which is exact up to that interpolation and costs one 2x2 product per sample.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from cmp.errors import ParameterError
from cmp.kernels import VonMisesBasis, weighted_sum
from cmp.params import bounded, check_bounds
from cmp.regression import RecursiveRegression, RegressionParams
from cmp.trajectory import Trajectory


@dataclass(frozen=True)
class DMPParams:
    """Parameters of the periodic DMP."""

    alpha_z: float = bounded(8.0, 0.0, 1e4, "", "Eq. (2)", lo_open=True)
    beta_z: float = bounded(2.0, 0.0, 1e4, "", "Eq. (2); alpha_z = 4 beta_z is critical damping", lo_open=True)
    basis: VonMisesBasis = field(default_factory=lambda: VonMisesBasis(50))  # Eq. (3)
    regression: RegressionParams = field(default_factory=RegressionParams)  # Eqs. (5)-(7)
    passes: int = bounded(5, 1, 1000, "", "periods of the demonstration fed to the recursive regression", integer=True)
    method: str = "recursive"  # "recursive" (Eqs. 5-7, the paper) or "least_squares" (global fit)
    ridge: float = bounded(1e-8, 0.0, 1.0, "", "regularisation of the least-squares fit")

    def __post_init__(self) -> None:
        if self.method not in ("recursive", "least_squares"):
            raise ParameterError(f"method must be 'recursive' or 'least_squares', got {self.method!r}")
        check_bounds(self, "DMP ")


def forcing_target(traj: Trajectory, g: np.ndarray, omega: float, params: DMPParams) -> np.ndarray:
    """Eq. (4): the f that makes Eq. (2) reproduce the demonstration, shape (K, D)."""
    a, b = params.alpha_z, params.beta_z
    return traj.ydd / omega**2 - a * (b * (g - traj.y) - traj.yd / omega)  # Eq. (4)


def dmp_derivatives(y, z, phi_f, g, omega, params: DMPParams):
    """Right-hand side of Eq. (2) for a forcing value phi_f = f(phi): returns (z', y')."""
    a, b = params.alpha_z, params.beta_z
    return omega * (a * (b * (g - y) - z) + phi_f), omega * z  # Eq. (2)


def _expm(M: np.ndarray) -> np.ndarray:
    """Matrix exponential of a small matrix by scaling, an order-16 Taylor series and squaring."""
    s = max(0, int(np.ceil(np.log2(max(np.abs(M).sum(axis=1).max(), 1e-300)))) + 1)
    A = M / 2.0**s
    E, term = np.eye(len(M)), np.eye(len(M))
    for k in range(1, 17):
        term = term @ A / k
        E = E + term
    for _ in range(s):
        E = E @ E
    return E


@functools.lru_cache(maxsize=64)
def discretize(omega: float, dt: float, params: DMPParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact first-order-hold discretisation of Eq. (2) for state x = (y, z) and input
    u = alpha_z beta_z g + f: x_{k+1} = Phi x_k + G0 u_k + G1 (u_{k+1} - u_k).
    """
    a, b = params.alpha_z, params.beta_z
    M = np.zeros((4, 4))
    M[:2, :2] = omega * dt * np.array([[0.0, 1.0], [-a * b, -a]])
    M[:2, 2] = omega * dt * np.array([0.0, 1.0])
    M[2, 3] = 1.0
    E = _expm(M)
    E.setflags(write=False)  # cached: shared by every caller
    return E[:2, :2], E[:2, 2], E[:2, 3]


def matrix_powers(Phi: np.ndarray, K: int) -> np.ndarray:
    """Phi^0 .. Phi^(K-1), shape (K, m, m), by repeated doubling (log2 K batched products)."""
    out = np.empty((K,) + Phi.shape)
    out[0] = np.eye(len(Phi))
    n, M = 1, Phi
    while n < K:
        m = min(n, K - n)
        out[n : n + m] = out[:m] @ M  # Phi^(n + i) = Phi^i Phi^n
        M, n = M @ M, n + m
    return out


def linear_recurrence(Phi: np.ndarray, x0: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x_0 = x0, x_(k+1) = Phi x_k + b_k for k < K - 1, all at once: shape (K, m, D).

    x_k = Phi^k x0 + sum_(j<k) Phi^(k-1-j) b_j is a convolution with the powers of Phi,
    computed by FFT; for a stable Phi the powers decay and the result matches the loop to
    rounding.
    """
    K = len(b)
    h = matrix_powers(Phi, K)  # (K, m, m)
    n_fft = 1 << (2 * K - 1).bit_length()
    # FFT along a contiguous last axis: (m, m, K) and (m, D, K)
    hf = np.fft.rfft(np.ascontiguousarray(h.transpose(1, 2, 0)), n_fft)
    bf = np.fft.rfft(np.ascontiguousarray(b.transpose(1, 2, 0)), n_fft)
    conv = np.fft.irfft(np.einsum("ijf,jdf->idf", hf, bf), n_fft)[..., : K - 1]  # (m, D, K - 1)
    x = h @ x0  # (K, m, D): Phi^k x0
    x[1:] += conv.transpose(2, 0, 1)
    return x


class PeriodicDMP:
    """A learned periodic DMP: frequency Omega [rad/s], anchor g (D,), weights w (N, D)."""

    def __init__(
        self,
        omega: float,
        g: np.ndarray,
        w: np.ndarray,
        y0: np.ndarray,
        z0: np.ndarray,
        params: DMPParams | None = None,
    ):
        self.params = params or DMPParams()
        self.omega = float(omega)
        self.g = np.asarray(g, float).copy()
        self.w = np.asarray(w, float).copy()
        self.y0 = np.asarray(y0, float).copy()
        self.z0 = np.asarray(z0, float).copy()
        if not (np.isfinite(self.omega) and self.omega > 0):
            raise ParameterError(f"frequency Omega must be positive, got {omega!r}")
        n, d = self.params.basis.n, self.g.shape[0]
        for name, arr, shape in (("w", self.w, (n, d)), ("y0", self.y0, (d,)), ("z0", self.z0, (d,))):
            if arr.shape != shape:
                raise ParameterError(f"{name} must have shape {shape}, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ParameterError(f"{name} must be finite")

    @property
    def period(self) -> float:
        """Period 2 pi / Omega [s]."""
        return 2.0 * np.pi / self.omega

    @classmethod
    def fit(cls, demo: Trajectory, params: DMPParams | None = None) -> PeriodicDMP:
        """Learn from one demonstrated period (samples at t = 0, dt, ..., T - dt).

        Omega = 2 pi / T, g is the mean position, and the weights come from ``params.passes``
        sweeps of the recursive regression (Eqs. 5-7) over the targets of Eq. (4).
        """
        params = params or DMPParams()
        omega = 2.0 * np.pi / demo.period
        g = demo.y.mean(axis=0)
        f_t = forcing_target(demo, g, omega, params)
        psi = params.basis.activations(omega * demo.t)
        if params.method == "least_squares":
            phi_n = psi / psi.sum(axis=1, keepdims=True)
            A = phi_n.T @ phi_n + params.ridge * np.eye(params.basis.n)
            w = np.linalg.solve(A, phi_n.T @ f_t)
        else:
            reg = RecursiveRegression(params.basis.n, demo.y.shape[1], params.regression)
            reg.fit_targets(psi, f_t, params.passes)  # Eqs. (5)-(7), passes x K samples
            w = reg.w
        return cls(omega, g, w, demo.y[0], demo.yd[0] / omega, params)

    def forcing(self, phi: np.ndarray | float) -> np.ndarray:
        """Eq. (3): f(phi), shape S + (D,)."""
        return weighted_sum(self.params.basis.activations(phi), self.w)

    def rollout(self, dt: float, n_samples: int) -> Trajectory:
        """Integrate Eq. (2) from (y0, z0, phi = 0) and sample it every dt for n_samples."""
        if n_samples < 2:
            raise ParameterError("a rollout needs at least 2 samples")
        a, b, omega = self.params.alpha_z, self.params.beta_z, self.omega
        Phi, G0, G1 = discretize(omega, dt, self.params)
        u = a * b * self.g + self.forcing(omega * dt * np.arange(n_samples + 1))  # (K+1, D)
        du = np.diff(u, axis=0)
        inputs = G0[None, :, None] * u[:-1, None, :] + G1[None, :, None] * du[:, None, :]  # (K, 2, D)
        x = linear_recurrence(Phi, np.stack([self.y0, self.z0]), inputs)  # Eq. (2), exactly discretised
        y, z = x[:, 0], x[:, 1]
        zd, yd = dmp_derivatives(y, z, u[:-1] - a * b * self.g, self.g, omega, self.params)
        return Trajectory(dt, y, yd, omega * zd)

    def fit_error(self, demo: Trajectory) -> float:
        """RMS over samples of |y_dmp - y_demo| [m] for a rollout on the demonstration's grid."""
        r = self.rollout(demo.dt, demo.n_samples)
        return float(np.sqrt(np.mean(np.sum((r.y - demo.y) ** 2, axis=1))))
