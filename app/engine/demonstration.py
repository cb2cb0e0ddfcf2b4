"""Turning a demonstrated path into one period a periodic DMP can learn.

A dragged or scripted path rarely ends where it started. It is closed into one period by a
minimum-jerk return to its start (duration proportional to the gap, at the path's mean speed),
resampled at the control step, then made feasible (:mod:`app.engine.feasibility`): smoothed to
the harmonics the primitives resolve and slowed to what the arm tracks under the current gains.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from app.engine.feasibility import Feasibility, Limits, harmonic_cutoff, lowpass_periodic, peaks, slow_factor
from cmp.errors import ParameterError
from cmp.kernels import VonMisesBasis
from cmp.periodic_dmp import PeriodicDMP
from cmp.trajectory import Trajectory, minimum_jerk

MAX_UNDO = 10  # [-], demonstrations that can be undone in a row
MIN_PERIOD = 0.4  # [s]
MAX_PERIOD = 30.0  # [s]
MIN_EXTENT = 0.02  # [m], least distance of a demonstration's farthest point from its start


@dataclass(frozen=True, eq=False)
class Undo:
    """What a demonstration replaced: target j's DMP, its target point and the shown taught path."""

    target: int
    dmp: PeriodicDMP
    position: tuple[float, ...]
    demonstration: np.ndarray | None


@dataclass(frozen=True)
class Taught:
    """What learning a demonstration did: the target it went to, the DMP's fit error [m] to the
    feasible path, and what the feasibility step changed."""

    target: int
    fit_error_m: float
    feasibility: Feasibility


def close_path(dt: float, positions: np.ndarray) -> tuple[np.ndarray, float]:
    """Append a return to the start; returns the closed path's samples (M', 2) at step dt."""
    y = np.asarray(positions, float)
    gap = float(np.linalg.norm(y[-1] - y[0]))
    length = float(np.sum(np.linalg.norm(np.diff(y, axis=0), axis=1)))
    duration = len(y) * dt
    if gap < 1e-3:
        return y, dt
    speed = max(length / max(duration, dt), 1e-3)
    n_back = max(int(np.ceil(1.5 * gap / speed / dt)), 4)  # 1.5: minimum jerk peaks at 1.9x mean
    s = minimum_jerk(np.arange(1, n_back + 1) / (n_back + 1))[0]
    back = y[-1] + s[:, None] * (y[0] - y[-1])
    return np.vstack([y, back]), dt


def resample_periodic(dt_in: float, y: np.ndarray, dt_out: float) -> np.ndarray:
    """Linear resampling of one period (wrapping to the start) onto a grid of step dt_out."""
    period = len(y) * dt_in
    n_out = int(round(period / dt_out))
    t_in = np.arange(len(y) + 1) * dt_in
    closed = np.vstack([y, y[:1]])
    t_out = np.arange(n_out) * (period / n_out)
    return np.stack([np.interp(t_out, t_in, closed[:, d]) for d in range(y.shape[1])], axis=1)


def demonstration_trajectory(
    dt: float,
    positions,
    control_dt: float,
    reach: float,
    bases: Sequence[VonMisesBasis],
    bandwidth: float | None,
    limits_of: Callable[[Trajectory], Limits | None],
    d: int = 2,
) -> tuple[Trajectory, Feasibility]:
    """Validate, close, resample, smooth and slow a demonstrated path into one period at control_dt.

    bases: the DMP's and the TP's kernels. bandwidth: the TP's Q-filter band
    [Hz] or None. limits_of: the arm's :class:`Limits` along a smoothed period (None: none).
    d: the task dimension, the numbers of each position.
    """
    y = np.asarray(positions, float)
    if y.ndim != 2 or y.shape[1] != d or len(y) < 4:
        axes = ", ".join("xyz"[:d])
        raise ParameterError(f"positions must be at least 4 points [{axes}], got shape {y.shape}")
    if not (np.isfinite(dt) and dt > 0):
        raise ParameterError(f"dt must be positive, got {dt!r}")
    if not np.all(np.isfinite(y)):
        raise ParameterError("positions must be finite")
    extent = float(np.linalg.norm(y - y[0], axis=1).max())
    if extent < MIN_EXTENT:
        raise ParameterError(
            f"the demonstration does not move: its farthest point is {extent * 1e3:.1f} mm from its start; "
            f"a path must move at least {MIN_EXTENT * 1e3:.0f} mm to teach a movement"
        )
    far = float(np.linalg.norm(y, axis=1).max())
    if far >= 0.98 * reach:
        raise ParameterError(f"the path leaves the arm's reach ({far:.2f} m >= {0.98 * reach:.2f} m)")
    closed, _ = close_path(dt, y)
    period = len(closed) * dt
    if not MIN_PERIOD <= period <= MAX_PERIOD:
        raise ParameterError(
            f"the closed demonstration lasts {period:.2f} s; it must be in [{MIN_PERIOD}, {MAX_PERIOD}] s"
        )
    y_c = resample_periodic(dt, closed, control_dt)
    period = len(y_c) * control_dt
    m_c = harmonic_cutoff(bases, period, bandwidth)
    smooth = lowpass_periodic(y_c, control_dt, m_c)
    v, a = peaks(smooth)
    limits = limits_of(smooth)
    s = slow_factor(v, a, limits)
    if s * period > MAX_PERIOD:
        raise ParameterError(
            f"the demonstration is too fast for the arm under these gains: it would have to be slowed "
            f"{s:.1f}x to {s * period:.0f} s (at most {MAX_PERIOD:.0f} s); drag it more slowly or raise Kp"
        )
    n_out = max(len(y_c), int(np.ceil(s * len(y_c))))
    traj = lowpass_periodic(y_c, control_dt, m_c, n_out) if n_out > len(y_c) else smooth
    moved = float(np.sqrt(np.mean(np.sum((smooth.y - y_c) ** 2, axis=1))))
    report = Feasibility(
        return_s=(len(closed) - len(y)) * dt,
        harmonics=int(np.floor(m_c)),
        cutoff_hz=m_c / traj.period,
        smoothing_m=moved,
        slow_factor=n_out / len(y_c),
        period_s=traj.period,
        v_peak=v,
        a_peak=a,
        limits=limits,
    )
    return traj, report
