"""One execution of a movement: the controller of Eq. (8) at the control step, the arm's
forward dynamics (Pinocchio ABA) at a finer physics step, optional wall contact.

Integration: the control torque is held over ``substeps`` physics steps of semi-implicit
(symplectic) Euler, v += a h, q += v h. A plain 0.01 s Euler step leaves a tracking floor of
several millimetres and destabilises stiffer null-space damping; 1 ms physics steps under the
paper's 0.01 s control step remove both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from cmp.arm import PlanarArm
from cmp.contact import Wall
from cmp.controller import Gains, control_law, null_space_projector, pseudo_inverse
from cmp.errors import ParameterError
from cmp.torque_primitive import learning_error
from cmp.trajectory import Trajectory


@dataclass(frozen=True)
class SimParams:
    """Time steps and divergence limits of an execution."""

    dt: float = 0.01  # [s], control step, Sec. 3
    substeps: int = 10  # [-], physics steps per control step (1 ms)
    max_joint_speed: float = 50.0  # [rad/s], beyond this the execution counts as diverged
    max_torque: float = 1e5  # [N m], beyond this the execution counts as diverged

    def __post_init__(self) -> None:
        if not (np.isfinite(self.dt) and 1e-4 <= self.dt <= 0.1):
            raise ParameterError(f"control step dt must be in [1e-4, 0.1] s, got {self.dt!r}")
        if not 1 <= self.substeps <= 100:
            raise ParameterError(f"substeps must be in [1, 100], got {self.substeps!r}")

    @property
    def h(self) -> float:
        """Physics step [s]."""
        return self.dt / self.substeps


@dataclass(frozen=True, eq=False)
class Execution:
    """What one execution recorded at each of its K control steps (read-only arrays).

    Attributes:
        t: [s] (K,). y_d, y: desired and actual end-effector positions [m] (K, 2).
        yd_d, yd: velocities [m/s] (K, 2). q, v: joint angles [rad] and speeds [rad/s] (K, n).
        a: joint accelerations by ABA at the start of each step [rad/s^2] (K, n).
        tau: applied torques of Eq. (8) [N m] (K, n). tau_f: their TP part [N m] (K, n).
        e_learn: errors of Eq. (10) (K, n). force: contact force on the arm, mean over the
        step [N] (K, 2). impulse: integral of |force| [N s].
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

    def __post_init__(self) -> None:
        for name in ("t", "y_d", "y", "yd_d", "yd", "q", "v", "a", "tau", "tau_f", "e_learn", "force"):
            getattr(self, name).setflags(write=False)

    @property
    def tracking_error(self) -> np.ndarray:
        """|y_d - y| at every step [m], shape (K,)."""
        return np.linalg.norm(self.y_d - self.y, axis=1)

    @property
    def rms_error(self) -> float:
        """RMS of |y_d - y| over the movement [m]."""
        return float(np.sqrt(np.mean(self.tracking_error**2))) if len(self.t) else float("nan")

    @property
    def max_error(self) -> float:
        """Max of |y_d - y| over the movement [m]."""
        return float(self.tracking_error.max()) if len(self.t) else float("nan")


def _contact(arm: PlanarArm, wall: Wall, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joint torques and total force of the wall on the link tips at (q, v)."""
    pin.framesForwardKinematics(arm.model, arm.data, q)
    tips = np.array([arm.data.oMf[f].translation[:2] for f in arm.tips])
    if np.all(wall.signed_distance(tips) > 0):
        return np.zeros(arm.n), np.zeros(2)
    pin.computeJointJacobians(arm.model, arm.data, q)
    Js = np.array(arm.tip_jacobians())  # (n, 2, n)
    F = wall.force(tips, Js @ v)  # (n, 2)
    return np.einsum("kij,ki->j", Js, F), F.sum(axis=0)


def execute(
    arm: PlanarArm,
    q0: np.ndarray,
    reference: Trajectory,
    tau_f: np.ndarray,
    gains: Gains,
    sim: SimParams | None = None,
    wall: Wall | None = None,
    learning_gains: tuple[float, float] = (20.0, 10.0),
) -> Execution:
    """Run one execution from (q0, v = 0) along the reference, K = reference.n_samples steps.

    Args:
        arm: the arm (its Data is used and overwritten).
        q0: initial joint angles [rad], shape (n,).
        reference: desired y_d, y_d', y_d'' at the control step, shape (K, 2) each.
        tau_f: feed-forward TP torques at each control step [N m], shape (K, n) (Eq. 9
            evaluated along the phase once per execution); zeros for pure feedback.
        gains: feedback gains of Eq. (8).
        sim: time steps and divergence limits; reference.dt must equal sim.dt.
        wall: optional wall.
        learning_gains: (alpha_t, beta_t) for the errors of Eq. (10) recorded on the way.
    """
    sim = sim or SimParams()
    if abs(reference.dt - sim.dt) > 1e-12:
        raise ParameterError(f"reference step {reference.dt} s differs from control step {sim.dt} s")
    K, n, h = reference.n_samples, arm.n, sim.h
    if tau_f.shape != (K, n):
        raise ParameterError(f"tau_f must have shape {(K, n)}, got {tau_f.shape}")
    alpha_t, beta_t = learning_gains
    rec = {k: np.zeros((K, n)) for k in ("q", "v", "a", "tau", "e_learn")}
    rec.update({k: np.zeros((K, 2)) for k in ("y", "yd", "force")})
    q, v, a = np.array(q0, float), np.zeros(n), np.zeros(n)
    total_impulse, diverged, k_end = 0.0, None, K
    y_dd = np.zeros(2)
    for k in range(K):
        y, yd, J = arm.task_state(q, v)
        Jp = pseudo_inverse(J)
        e, e_d = reference.y[k] - y, reference.yd[k] - yd
        if gains.ki:
            y_dd = arm.task_acceleration(q, v, a)  # measured, from the last ABA step
        tau = control_law(Jp, null_space_projector(J, Jp), e, e_d, reference.ydd[k] - y_dd, v, tau_f[k], gains)
        rec["y"][k], rec["yd"][k], rec["q"][k], rec["v"][k], rec["tau"][k] = y, yd, q, v, tau
        rec["e_learn"][k] = Jp @ (alpha_t * e + beta_t * e_d)  # Eq. (10), = learning_error(...)
        force_sum = np.zeros(2)
        for sub in range(sim.substeps):
            tau_total = tau
            if wall is not None:
                tau_c, F = _contact(arm, wall, q, v)
                tau_total = tau + tau_c
                force_sum += F
                total_impulse += float(np.hypot(*F)) * h
            a = pin.aba(arm.model, arm.data, q, v, tau_total)
            if sub == 0:
                rec["a"][k] = a
            v = v + a * h
            q = q + v * h
        rec["force"][k] = force_sum / sim.substeps
        if not (np.all(np.isfinite(v)) and np.all(np.isfinite(tau))):
            diverged = f"non-finite state at t = {k * sim.dt:.2f} s"
        elif np.abs(v).max() > sim.max_joint_speed:
            diverged = f"joint speed {np.abs(v).max():.3g} rad/s > {sim.max_joint_speed:g} at t = {k * sim.dt:.2f} s"
        elif np.abs(tau).max() > sim.max_torque:
            diverged = f"torque {np.abs(tau).max():.3g} N m > {sim.max_torque:g} at t = {k * sim.dt:.2f} s"
        if diverged:
            k_end = k + 1
            break
    s = slice(0, k_end)
    return Execution(
        t=reference.t[s].copy(),
        y_d=reference.y[s].copy(),
        y=rec["y"][s],
        yd_d=reference.yd[s].copy(),
        yd=rec["yd"][s],
        q=rec["q"][s],
        v=rec["v"][s],
        a=rec["a"][s],
        tau=rec["tau"][s],
        tau_f=np.array(tau_f[s]),
        e_learn=rec["e_learn"][s],
        force=rec["force"][s],
        impulse=total_impulse,
        diverged=diverged,
    )


__all__ = ["Execution", "SimParams", "execute", "learning_error"]
