"""Von Mises kernels on the phase circle and their normalised weighted sum.

Both the DMP forcing term (Eq. 3) and the torque primitive (Eq. 9) of [Petric2014]_ are
normalised sums of the same periodic kernels

    psi_i(phi) = exp(h (cos(phi - c_i) - 1)),   c_i = 2 pi i / N,  i = 0..N-1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cmp.errors import ParameterError
from cmp.params import bounded, check_bounds


@dataclass(frozen=True)
class VonMisesBasis:
    """N von Mises kernels equally spaced on [0, 2 pi).

    Attributes:
        n: number of kernels N [-].
        h: kernel width h [-]; ``None`` picks ``2.5 * n``, the usual choice for periodic DMPs
            (neighbouring kernels then overlap at about exp(-1.2) of their peak).
    """

    n: int = bounded(40, 2, 2000, "", "number of kernels N, Eq. (3)", integer=True, slider=(5, 200))
    h: float | None = None  # [-], Eq. 3

    def __post_init__(self) -> None:
        check_bounds(self, "kernels: ")
        if self.h is not None and not (np.isfinite(self.h) and self.h > 0.0):
            raise ParameterError(f"kernel width h must be positive and finite, got {self.h!r}")

    @property
    def width(self) -> float:
        """The width h actually used [-]."""
        return 2.5 * self.n if self.h is None else float(self.h)

    @property
    def centers(self) -> np.ndarray:
        """Kernel centres c_i [rad], shape (N,)."""
        return 2.0 * np.pi * np.arange(self.n) / self.n

    def activations(self, phi: np.ndarray | float) -> np.ndarray:
        """Kernel activations psi_i(phi) of Eq. (3).

        Args:
            phi: phase [rad], any shape S.

        Returns:
            psi, shape S + (N,), every entry in [0, 1] (far from its centre a narrow kernel
            underflows to exactly 0).
        """
        half = 0.5 * np.asarray(phi, dtype=float)[..., None]
        c = 0.5 * self.centers
        # cos(phi - c_i) - 1 = -2 sin^2((phi - c_i) / 2), and the sine of the half difference by the
        # angle-difference identity: trig calls per phase and per kernel, not per pair, and the
        # peak stays exactly 1 (no cancellation near the centre)
        s = np.sin(half) * np.cos(c) - np.cos(half) * np.sin(c)
        return np.exp(-2.0 * self.width * s * s)  # Eq. (3)

    def normalized_activations(self, phi: np.ndarray | float) -> np.ndarray:
        """psi_i / sum_j psi_j, shape S + (N,); rows sum to one."""
        psi = self.activations(phi)
        return psi / psi.sum(axis=-1, keepdims=True)


def weighted_sum(psi: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Normalised weighted kernel sum, Eq. (3) for f(phi) and Eq. (9) for tau_f(phi).

    Args:
        psi: kernel activations, shape S + (N,).
        w: weights, shape (N,) for one DOF or (N, D) for D DOFs in parallel.

    Returns:
        sum_i psi_i w_i / sum_i psi_i, shape S (one DOF) or S + (D,).
    """
    return (psi @ w) / psi.sum(axis=-1)[..., None] if np.ndim(w) == 2 else (psi @ w) / psi.sum(axis=-1)
