"""A derivative-free minimiser: the Nelder-Mead simplex, deterministic, for the few
hyper-parameters of :class:`cmp.task_regression.GaussianProcess` (numpy only; scipy is not a
dependency of the library)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def nelder_mead(
    f: Callable[[np.ndarray], float], x0: np.ndarray, step: float = 0.5, iterations: int = 400, tol: float = 1e-7
) -> tuple[np.ndarray, float]:
    """Minimise f from x0 by the Nelder-Mead simplex (standard coefficients 1, 2, 0.5, 0.5);
    deterministic. Returns the best point and its value."""
    n = len(x0)
    simplex = np.vstack([x0, x0 + step * np.eye(n)])
    values = np.array([f(x) for x in simplex])
    for _ in range(iterations):
        order = np.argsort(values)
        simplex, values = simplex[order], values[order]
        if abs(values[-1] - values[0]) <= tol * (abs(values[0]) + 1e-12):
            break
        centroid = simplex[:-1].mean(axis=0)
        xr = centroid + (centroid - simplex[-1])
        fr = f(xr)
        if fr < values[0]:
            xe = centroid + 2.0 * (centroid - simplex[-1])
            fe = f(xe)
            simplex[-1], values[-1] = (xe, fe) if fe < fr else (xr, fr)
        elif fr < values[-2]:
            simplex[-1], values[-1] = xr, fr
        else:
            xc = centroid + 0.5 * (simplex[-1] - centroid)
            fc = f(xc)
            if fc < values[-1]:
                simplex[-1], values[-1] = xc, fc
            else:
                simplex[1:] = simplex[0] + 0.5 * (simplex[1:] - simplex[0])
                values[1:] = [f(x) for x in simplex[1:]]
    i = int(np.argmin(values))
    return simplex[i], float(values[i])


__all__ = ["nelder_mead"]
