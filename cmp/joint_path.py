"""Redundancy resolution: the joint path q_d(t) that realises a task path y_d(t) exactly.

The arm has more joints than the task has dimensions, so y_d(t) leaves the posture free: Eq. (8)
of [Petric2014]_ only damps the null-space motion, and under the low gains the arm drifts
through its null space (its wrist ends a reach up to 2.4 rad from where it began, its elbow
flips). We resolve the redundancy as robotics practice does, by closed-loop inverse kinematics
with a secondary posture task in the null space (Siciliano's CLIK with a null-space gradient
term; the "posture task" of operational-space control):

    q_d'  = J# y_d' + k_0 N (q_r - q_d)                                       (posture, departure)
    q_d'' = J#' y_d' + J# y_d'' + k_0 (N' (q_r - q_d) - N q_d')

with J# = J^T (J J^T)^-1, N = I - J# J, N' = -(J#' J + J# J'),
J#' = J'^T A^-1 - J^T A^-1 (J' J^T + J J'^T) A^-1 and A = J J^T, J' from Pinocchio's frame
Jacobian time variation. The rest posture q_r is the movement's start q0, so the path leaves
from and returns to the posture the arm starts in, and k_0 sets how fast a null-space
excursion decays [1/s]. After each integration step the path is projected back onto y_d (a
Newton step in the range of J#), so f(q_d) = y_d to 1e-12 m at every sample, and the
derivatives above are analytic (no finite differences): J q_d' = y_d' and
J q_d'' + J' q_d' = y_d'' hold to rounding (tests check both).

The controller tracks this path in the null space and the torque primitive learns its null-space
error too (:mod:`cmp.controller`); its inverse dynamics RNEA(q_d, q_d', q_d'') is the ideal
torque the learned TP is compared with (:func:`cmp.learning.ideal_path_torques`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from cmp.arm import PlanarArm
from cmp.errors import ParameterError
from cmp.params import bounded, check_bounds
from cmp.trajectory import Trajectory


@dataclass(frozen=True)
class PostureParams:
    """How the null space is resolved (departure from Eq. 8, see the module docstring)."""

    rate: float = bounded(10.0, 0.0, 1e3, "1/s", "k_0: how fast the joint path returns to the rest posture")
    max_step: float = bounded(
        0.01, 0.0, 1.0, "s", "the path is integrated at steps no finer than this, then interpolated", lo_open=True
    )

    def __post_init__(self) -> None:
        check_bounds(self, "posture ")


@dataclass(frozen=True, eq=False)
class JointPath:
    """A joint trajectory at the control step (read-only arrays).

    Attributes:
        q: joint angles q_d [rad], (K, n). v: velocities q_d' [rad/s], (K, n).
        a: accelerations q_d'' [rad/s^2], (K, n). task_error: max |f(q_d) - y_d| over the
        samples [m]. inertia: the joint-space inertia M(q_d) of a model at every sample
        [kg m^2], (K, n, n), or None: the learner's model of the arm (:meth:`with_inertia`).
    """

    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    task_error: float
    inertia: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in ("q", "v", "a", "inertia"):
            if getattr(self, name) is not None:
                getattr(self, name).setflags(write=False)

    def with_inertia(self, arm: PlanarArm) -> JointPath:
        """This path with ``arm``'s M(q_d) at every sample (CRBA)."""
        return replace(self, inertia=np.array([arm.mass_matrix(q) for q in self.q]))


def _pinv_rate(J: np.ndarray, Jd: np.ndarray, Ai: np.ndarray) -> np.ndarray:
    """The time derivative J#' of J# for a full-rank (m, n) Jacobian J, its derivative J' and
    Ai = (J J^T)^-1."""
    return Jd.T @ Ai - J.T @ Ai @ (Jd @ J.T + J @ Jd.T) @ Ai


def _fk_jacobian(arm: PlanarArm, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """End-effector position and task Jacobian at q from one kinematic pass."""
    return arm.position_and_jacobian(q)


def _norm(x: np.ndarray) -> float:
    """np.linalg.norm of a vector, which is sqrt(x . x), without its dispatch (a tenth of the cost)."""
    return math.sqrt(x.dot(x))


def _pinv(J: np.ndarray) -> np.ndarray:
    return J.T @ np.linalg.inv(J @ J.T)


def _project(
    arm: PlanarArm, q: np.ndarray, y: np.ndarray, tol: float = 1e-12, max_iter: int = 20
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The nearest point of {q : f(q) = y} along the range of J# (Newton steps); returns q, f(q), J(q)."""
    for _ in range(max_iter):
        f, J = _fk_jacobian(arm, q)
        err = y - f
        if _norm(err) < tol:
            return q, f, J
        q = q + J.T @ np.linalg.solve(J @ J.T, err)
    raise ParameterError(f"the task path passes a singularity near y = {np.round(y, 3).tolist()}")


def resolve(arm: PlanarArm, q_rest: np.ndarray, reference: Trajectory, params: PostureParams) -> JointPath:
    """The joint path of the module docstring along ``reference``, from q_r = ``q_rest``.

    Integrated by Heun's method at the reference's step (the task velocity is known at both ends
    of every step), then projected onto y_d. Raises ParameterError near a singularity.
    """
    q_rest = np.asarray(q_rest, float)
    K, n, dt, k0 = reference.n_samples, arm.n, reference.dt, params.rate
    y, yd, ydd = reference.y, reference.yd, reference.ydd
    qs, vs, accs = np.zeros((K, n)), np.zeros((K, n)), np.zeros((K, n))
    eye = np.eye(n)
    q, f, J = _project(arm, q_rest.copy(), y[0])
    worst = 0.0
    for k in range(K):
        A = J @ J.T
        if A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0] < 1e-10:  # det(J J^T) of the planar task's 2 x 2
            raise ParameterError(f"the task path passes a singularity near y = {np.round(y[k], 3).tolist()}")
        worst = max(worst, _norm(f - y[k]))
        Ai = np.linalg.inv(A)
        Jp = J.T @ Ai  # J# (as _pinv)
        N = eye - Jp @ J
        v = Jp @ yd[k] + k0 * N @ (q_rest - q)  # q_d' = J# y_d' + k_0 N (q_r - q_d)
        Jd = arm.jacobian_time_variation(q, v)
        Jpd = _pinv_rate(J, Jd, Ai)
        Nd = -(Jpd @ J + Jp @ Jd)
        qs[k], vs[k] = q, v
        accs[k] = Jpd @ yd[k] + Jp @ ydd[k] + k0 * (Nd @ (q_rest - q) - N @ v)
        if k + 1 < K:
            predictor = q + dt * v
            Jq = arm.jacobian(predictor)
            Jqp = _pinv(Jq)
            v_next = Jqp @ yd[k + 1] + k0 * (q_rest - predictor - Jqp @ (Jq @ (q_rest - predictor)))
            q, f, J = _project(arm, q + 0.5 * dt * (v + v_next), y[k + 1])
    return JointPath(qs, vs, accs, worst)


def interpolate(path: JointPath, node_step: float, factor: int, n_samples: int) -> JointPath:
    """``path`` (nodes ``node_step`` [s] apart) sampled ``factor`` times finer, ``n_samples`` samples
    from its first node.

    q between two nodes is the cubic Hermite interpolant of (q, q') and q' that of (q', q''),
    so both are exact to O(h^4) (h the nodes' step); q'' is interpolated linearly (O(h^2)).
    The path's time constant 1/k_0 and the motion's are hundreds of steps at the lab's 10 ms,
    so a path integrated there and interpolated to 1 ms differs from one integrated at 1 ms by
    far less than the integration's own error; it costs a tenth (an execution's path at 1 kHz
    is 2000 Pinocchio-backed steps of the ODE otherwise). ``task_error`` stays the nodes' worst.
    """
    if factor < 1 or n_samples > (len(path.q) - 1) * factor + 1:
        raise ParameterError(f"cannot take {n_samples} samples at 1/{factor} of a {len(path.q)}-node path")
    k = np.arange(n_samples)
    i = np.minimum(k // factor, len(path.q) - 2)
    s = ((k - i * factor) / factor)[:, None]  # [0, 1] within the node interval
    h00, h10 = 2 * s**3 - 3 * s**2 + 1, (s**3 - 2 * s**2 + s) * node_step
    h01, h11 = -2 * s**3 + 3 * s**2, (s**3 - s**2) * node_step

    def hermite(x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        return h00 * x[i] + h10 * dx[i] + h01 * x[i + 1] + h11 * dx[i + 1]

    return JointPath(
        hermite(path.q, path.v),
        hermite(path.v, path.a),
        (1 - s) * path.a[i] + s * path.a[i + 1],
        path.task_error,
    )


def posture_return(q: np.ndarray, q_end: np.ndarray | None = None) -> float:
    """||q(T) - q(0)||_inf over one period [rad]: how far the posture is from where it began
    (q_end: the posture after the last step; None: the last recorded sample)."""
    q = np.asarray(q)
    end = q[-1] if q_end is None else np.asarray(q_end)
    return float(np.max(np.abs(end - q[0])))
