"""What one execution of a movement recorded (:mod:`cmp.simulation` makes them)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np


@dataclass(frozen=True, eq=False)
class Execution:
    """What one execution recorded at each of its K control steps (read-only arrays).

    Attributes:
        t: [s] (K,). y_d, y: desired and actual end-effector positions [m] (K, d), d the task's
        dimension (2 for the planar arm, 3 for a 3-D one). yd_d, yd: velocities [m/s] (K, d).
        q, v: joint angles [rad] and speeds [rad/s] (K, n).
        a: joint accelerations by ABA at the start of each step [rad/s^2] (K, n).
        tau: the torques of Eq. (8) [N m] (K, n). tau_f: their TP part [N m] (K, n).
        e_learn: errors of Eq. (10) (K, n). force: contact force on the arm, mean over the
        step [N] (K, d). impulse: integral of |force| [N s]. q_end: joint angles at the end of
        the last step [rad] (n,). tau_g: the gravity compensation the controller added on top
        of tau [N m] (K, n), or None without. clipped: control steps at which the applied
        torque (tau + tau_g) exceeded a joint's effort limit and was clipped to it.
        diverged: None, or why the execution stopped early (arrays then end there).
    """

    t: np.ndarray
    y_d: np.ndarray
    y: np.ndarray
    yd_d: np.ndarray
    yd: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    tau: np.ndarray
    tau_f: np.ndarray
    e_learn: np.ndarray
    force: np.ndarray
    impulse: float
    diverged: str | None = None
    q_end: np.ndarray | None = None
    tau_g: np.ndarray | None = None
    clipped: int = 0

    def __post_init__(self) -> None:
        for name in ("t", "y_d", "y", "yd_d", "yd", "q", "v", "a", "tau", "tau_f", "e_learn", "force"):
            getattr(self, name).setflags(write=False)
        for name in ("q_end", "tau_g"):
            if getattr(self, name) is not None:
                getattr(self, name).setflags(write=False)

    @cached_property
    def tracking_error(self) -> np.ndarray:
        """|y_d - y| at every step [m], shape (K,) (read-only, computed once)."""
        e = np.linalg.norm(self.y_d - self.y, axis=1)
        e.setflags(write=False)
        return e

    @property
    def rms_error(self) -> float:
        """RMS of |y_d - y| over the movement [m]."""
        return float(np.sqrt(np.mean(self.tracking_error**2))) if len(self.t) else float("nan")

    @property
    def max_error(self) -> float:
        """Max of |y_d - y| over the movement [m]."""
        return float(self.tracking_error.max()) if len(self.t) else float("nan")
