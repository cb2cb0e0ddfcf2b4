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
torque the learned TP is compared with (:func:`cmp.ideal_torques.ideal_path_torques`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from cmp.errors import ParameterError
from cmp.params import bounded, check_bounds
from cmp.robot import Robot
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

    def with_inertia(self, arm: Robot) -> JointPath:
        """This path with ``arm``'s M(q_d) at every sample (CRBA)."""
        return replace(self, inertia=np.array([arm.mass_matrix(q) for q in self.q]))


def _mv(M: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Matrix-vector products over a batch: (B, i, j) x (B, j) -> (B, i)."""
    return (M @ x[..., None])[..., 0]


def _norm(x: np.ndarray) -> float:
    """np.linalg.norm of a vector, which is sqrt(x . x), without its dispatch (a tenth of the cost)."""
    return math.sqrt(x.dot(x))


def _project(
    arm: Robot, q: np.ndarray, y: np.ndarray, tol: float = 1e-12, max_iter: int = 20
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each of B postures q (B, n), the nearest point of {q : f(q) = y} (y (B, d)) along the
    range of J# (Newton steps, each posture until its own error is below tol); returns q, f(q), J(q)."""
    q = q.copy()
    f, J = np.zeros((len(q), arm.d)), np.zeros((len(q), arm.d, arm.n))
    todo = range(len(q))
    for _ in range(max_iter):
        for b in todo:
            f[b], J[b] = arm.position_and_jacobian(q[b])
        step = np.array([b for b in todo if not _norm(y[b] - f[b]) < tol], int)
        if not step.size:
            return q, f, J
        Js, err = J[step], y[step] - f[step]
        q[step] = q[step] + _mv(Js.swapaxes(-1, -2), np.linalg.solve(Js @ Js.swapaxes(-1, -2), err[..., None])[..., 0])
        todo = step.tolist()
    raise ParameterError(f"the task path passes a singularity near y = {np.round(y[todo[0]], 3).tolist()}")


def resolve(arm: Robot, q_rest: np.ndarray, reference: Trajectory, params: PostureParams) -> JointPath:
    """The joint path of the module docstring along ``reference``, from q_r = ``q_rest``.

    Integrated by Heun's method at the reference's step (the task velocity is known at both ends
    of every step), then projected onto y_d. Raises ParameterError near a singularity.
    """
    return resolve_batch(arm, np.asarray(q_rest, float)[None], [reference], params)[0]


def resolve_batch(
    arm: Robot, q_rest: np.ndarray, references: Sequence[Trajectory], params: PostureParams
) -> list[JointPath]:
    """:func:`resolve` for B references with the same step and length, from q_rest (B, n), in
    lockstep: the same numbers as one at a time (every product is each path's own), a third of
    the time for the 8 reaches, whose Pinocchio calls stay per path."""
    q_rest = np.asarray(q_rest, float)
    B, K, n, dt, k0 = len(references), references[0].n_samples, arm.n, references[0].dt, params.rate
    if any(r.n_samples != K or r.dt != dt for r in references) or q_rest.shape != (B, n):
        raise ParameterError(f"resolve_batch needs {B} references of one step and length and q_rest {(B, n)}")
    y, yd, ydd = (np.stack([getattr(r, a) for r in references]) for a in ("y", "yd", "ydd"))
    qs, vs, accs = np.zeros((B, K, n)), np.zeros((B, K, n)), np.zeros((B, K, n))
    eye = np.eye(n)
    q, f, J = _project(arm, q_rest.copy(), y[:, 0])
    worst = [0.0] * B
    for k in range(K):
        Jt = J.swapaxes(-1, -2)
        A = J @ Jt
        if arm.d == 2:
            singular = A[:, 0, 0] * A[:, 1, 1] - A[:, 0, 1] * A[:, 1, 0] < 1e-10  # det(J J^T), the planar task's 2 x 2
        else:
            singular = np.linalg.det(A) < 1e-10
        if singular.any():
            where = y[int(np.argmax(singular)), k]
            raise ParameterError(f"the task path passes a singularity near y = {np.round(where, 3).tolist()}")
        worst = [max(w, _norm(f[b] - y[b, k])) for b, w in enumerate(worst)]
        Ai = np.linalg.inv(A)
        Jp = Jt @ Ai  # J#
        N = eye - Jp @ J
        v = _mv(Jp, yd[:, k]) + _mv(k0 * N, q_rest - q)  # q_d' = J# y_d' + k_0 N (q_r - q_d)
        Jd = np.array([arm.jacobian_time_variation(q[b], v[b]) for b in range(B)])
        Jdt = Jd.swapaxes(-1, -2)
        Jpd = Jdt @ Ai - Jt @ Ai @ (Jd @ Jt + J @ Jdt) @ Ai  # J#'
        Nd = -(Jpd @ J + Jp @ Jd)
        qs[:, k], vs[:, k] = q, v
        accs[:, k] = _mv(Jpd, yd[:, k]) + _mv(Jp, ydd[:, k]) + k0 * (_mv(Nd, q_rest - q) - _mv(N, v))
        if k + 1 < K:
            predictor = q + dt * v
            Jq = np.array([arm.jacobian(p) for p in predictor])
            Jqt = Jq.swapaxes(-1, -2)
            Jqp = Jqt @ np.linalg.inv(Jq @ Jqt)
            v_next = _mv(Jqp, yd[:, k + 1]) + k0 * (q_rest - predictor - _mv(Jqp, _mv(Jq, q_rest - predictor)))
            q, f, J = _project(arm, q + 0.5 * dt * (v + v_next), y[:, k + 1])
    for b in range(B):
        why = arm.limit_violation(qs[b])
        if why is not None:
            k = int(np.argmax(np.any((qs[b] < arm.position_lower) | (qs[b] > arm.position_upper), axis=1)))
            raise ParameterError(f"{why} near y = {np.round(y[b, k], 3).tolist()}")
    return [JointPath(qs[b], vs[b], accs[b], worst[b]) for b in range(B)]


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
