"""The learned TP against the torque it should be: inverse dynamics of the desired motion (the
honest "TP vs ID"), of the executed one (only the feedback share, kept for comparison), and the
relative RMS that compares them (README, *What the numbers mean*).

Under gravity compensation the controller already adds the nominal model's g(q), so the TP's
share of the inverse dynamics is RNEA minus that g(q); both functions return that share."""

from __future__ import annotations

import numpy as np

from cmp.execution import Execution
from cmp.joint_path import JointPath
from cmp.robot import Robot


def ideal_torques(arm: Robot, execution: Execution) -> np.ndarray:
    """RNEA torques of the executed joint motion (q, q', q'') [N m], shape (K, n).

    With ABA's own accelerations this is the torque that was applied (plus contact), to
    rounding: comparing the TP with it measures only the feedback share, not the TP.
    """
    motion = zip(execution.q, execution.v, execution.a)
    return np.array([arm.inverse_dynamics(q, v, a) - arm.gravity_torques(q) for q, v, a in motion])


def ideal_path_torques(arm: Robot, path: JointPath) -> np.ndarray:
    """Inverse dynamics of the desired motion, RNEA(q_d, q_d', q_d'') along the joint path that
    realises y_d (:mod:`cmp.joint_path`) [N m], shape (K, n): the torque a perfect TP would
    give (Fig. 2's ideal), less the gravity compensation where the controller adds it."""
    return np.array([arm.inverse_dynamics(q, v, a) - arm.gravity_torques(q) for q, v, a in zip(path.q, path.v, path.a)])


def feedback_share(execution: Execution) -> float:
    """||tau - tau_f|| / ||tau|| over the execution: the share of the applied torque that came
    from feedback (what "TP vs RNEA of the executed motion" measured)."""
    total = float(np.linalg.norm(execution.tau))
    return float(np.linalg.norm(execution.tau - execution.tau_f)) / max(total, 1e-12)


def relative_rms(a: np.ndarray, b: np.ndarray) -> float:
    """RMS of (a - b) relative to the RMS of b, over all samples and joints."""
    return float(np.sqrt(np.mean((a - b) ** 2)) / max(np.sqrt(np.mean(b**2)), 1e-12))
