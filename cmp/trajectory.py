"""Sampled task-space trajectories: one period of a movement with its derivatives."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from cmp.errors import ParameterError


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Trajectory:
    """K samples of a D-dimensional trajectory at a fixed step.

    Attributes:
        dt: sample step [s].
        y: positions [m], shape (K, D).
        yd: velocities [m/s], shape (K, D).
        ydd: accelerations [m/s^2], shape (K, D).
    """

    dt: float
    y: np.ndarray
    yd: np.ndarray
    ydd: np.ndarray

    def __post_init__(self) -> None:
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ParameterError(f"sample step dt must be positive, got {self.dt!r}")
        for name in ("y", "yd", "ydd"):
            a = _frozen(getattr(self, name))
            if a.ndim != 2 or a.shape[0] < 2:
                raise ParameterError(f"{name} must have shape (K >= 2, D), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ParameterError(f"{name} must be finite")
            object.__setattr__(self, name, a)
        if not self.y.shape == self.yd.shape == self.ydd.shape:
            raise ParameterError("y, yd and ydd must have the same shape")

    @property
    def n_samples(self) -> int:
        return self.y.shape[0]

    @property
    def period(self) -> float:
        """Duration of the period the samples cover [s] (K dt: the last sample precedes the wrap)."""
        return self.n_samples * self.dt

    @property
    def t(self) -> np.ndarray:
        """Sample times [s], shape (K,)."""
        return np.arange(self.n_samples) * self.dt

    @classmethod
    def from_periodic_positions(cls, dt: float, y: np.ndarray) -> Trajectory:
        """Velocities and accelerations by central differences that wrap around the period."""
        y = np.asarray(y, dtype=float)
        if y.ndim == 1:
            y = y[:, None]
        yd = (np.roll(y, -1, axis=0) - np.roll(y, 1, axis=0)) / (2.0 * dt)
        ydd = (np.roll(y, -1, axis=0) - 2.0 * y + np.roll(y, 1, axis=0)) / dt**2
        return cls(dt, y, yd, ydd)


def minimum_jerk(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-jerk profile 10 s^3 - 15 s^4 + 6 s^5 and its first two derivatives in s."""
    return (
        10 * s**3 - 15 * s**4 + 6 * s**5,
        30 * s**2 - 60 * s**3 + 30 * s**4,
        60 * s - 180 * s**2 + 120 * s**3,
    )


def reach_and_return(start: ArrayLike, goal: ArrayLike, duration: float, dt: float) -> Trajectory:
    """One period: minimum-jerk reach from start to goal in duration/2, and back.

    Velocity and acceleration are zero at both turning points, so the period closes smoothly
    and the periodic DMP can encode it (Sec. 3 of [Petric2014]_).
    """
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    n = int(round(duration / dt))
    if n < 4:
        raise ParameterError(f"duration {duration} s is too short for dt {dt} s")
    t = np.arange(n) * dt
    half = duration / 2.0
    s = np.where(t < half, t / half, 2.0 - t / half)  # goes 0 -> 1 -> 0
    sign = np.where(t < half, 1.0, -1.0)
    p, dp, ddp = minimum_jerk(s)
    d = goal - start
    return Trajectory(
        dt,
        start + p[:, None] * d,
        (sign * dp / half)[:, None] * d,
        (ddp / half**2)[:, None] * d,
    )
