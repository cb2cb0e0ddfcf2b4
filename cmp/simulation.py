"""One execution of a movement: the controller of Eq. (8) at the control step, the arm's
forward dynamics (Pinocchio ABA) at a finer physics step, optional wall contact.

Integration: the control torque is held over ``substeps`` physics steps of semi-implicit
(symplectic) Euler, v += a h, q += v h. A plain 0.01 s Euler step leaves a tracking floor of
several millimetres and destabilises stiffer null-space damping; 1 ms physics steps under the
paper's 0.01 s control step remove both.
"""

from __future__ import annotations

from collections.abc import Generator, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from cmp.arm import PlanarArm
from cmp.contact import Wall
from cmp.controller import BatchGains, Gains, control_and_learning_errors
from cmp.errors import ParameterError
from cmp.execution import Execution
from cmp.joint_path import JointPath
from cmp.params import bounded, check_bounds
from cmp.torque_primitive import TPParams
from cmp.trajectory import Trajectory

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class SimParams:
    """Time steps and divergence limits of an execution."""

    dt: float = bounded(0.01, 1e-4, 0.1, "s", "control step, Sec. 3")
    substeps: int = bounded(10, 1, 100, "", "physics steps per control step (1 ms)", integer=True)
    max_joint_speed: float = bounded(
        50.0, 0.0, 1e4, "rad/s", "beyond this an execution counts as diverged", lo_open=True
    )
    max_torque: float = bounded(1e5, 0.0, 1e9, "N m", "beyond this an execution counts as diverged", lo_open=True)

    def __post_init__(self) -> None:
        check_bounds(self)

    @property
    def h(self) -> float:
        """Physics step [s]."""
        return self.dt / self.substeps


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


def start_velocities(arm: PlanarArm, q0: np.ndarray, yd0: np.ndarray, path_v0: np.ndarray | None) -> np.ndarray:
    """Joint velocities an execution starts with [rad/s], (B, n): moving with its reference.

    ILC learns a repeated error only if every trial starts in the same state as its reference
    (the identical initial condition, Arimoto et al. 1984); a periodic movement in its rhythm
    passes phase 0 at the reference's velocity. So an execution starts at (q0, q_d'(0)): the
    joint path's velocity where there is one (``path_v0``, (B, n)), else the least-squares joint
    velocity of y_d'(0) (``yd0``, (B, 2)). The paper's reaches start at rest (y_d'(0) = 0), so
    they start at rest; a taught path, smoothed round its period, rarely does, and starting it
    at rest cost it an error every iteration that no feedforward can learn (up to 10 mm).
    """
    if path_v0 is not None:
        return np.array(path_v0, float)
    v0 = np.zeros((len(q0), arm.n))
    for b in np.flatnonzero(np.any(yd0 != 0.0, axis=1)):
        v0[b] = np.linalg.lstsq(arm.jacobian(q0[b]), yd0[b], rcond=None)[0]
    return v0


def execute(
    arm: PlanarArm,
    q0: np.ndarray,
    reference: Trajectory,
    tau_f: np.ndarray,
    gains: Gains,
    sim: SimParams | None = None,
    wall: Wall | None = None,
    tp: TPParams | None = None,
    joint_path: JointPath | None = None,
) -> Execution:
    """Run one execution along the reference from q0, K = reference.n_samples steps, starting
    with the reference's velocity (:func:`start_velocities`; at rest for a rest-to-rest reach).

    Args:
        arm: the arm (its Data is used and overwritten).
        q0: initial joint angles [rad], shape (n,).
        reference: desired y_d, y_d', y_d'' at the control step, shape (K, 2) each.
        tau_f: feed-forward TP torques at each control step [N m], shape (K, n) (Eq. 9
            evaluated along the phase once per execution); zeros for pure feedback.
        gains: feedback gains of Eq. (8).
        sim: time steps and divergence limits; reference.dt must equal sim.dt.
        wall: optional wall.
        tp: the TP's parameters, whose alpha_t, beta_t and learn_null_space shape the errors of
            Eq. (10) recorded on the way (default ``TPParams()``).
        joint_path: the joint path q_d the null space tracks (:mod:`cmp.joint_path`), or None
            for the printed Eq. (8), which only damps the null space.
    """
    tau_f = np.asarray(tau_f, float)
    if tau_f.shape != (reference.n_samples, arm.n):
        raise ParameterError(f"tau_f must have shape {(reference.n_samples, arm.n)}, got {tau_f.shape}")
    paths = None if joint_path is None else [joint_path]
    return execute_batch(arm, q0, [reference], tau_f[None], [gains], sim, [wall], tp, paths)[0]


def execute_batch(
    arm: PlanarArm,
    q0: np.ndarray,
    references: Sequence[Trajectory],
    tau_f: np.ndarray,
    gains: Sequence[Gains],
    sim: SimParams | None = None,
    walls: Sequence[Wall | None] | None = None,
    tp: TPParams | None = None,
    joint_paths: Sequence[JointPath] | None = None,
) -> list[Execution]:
    """B executions of the same arm in lockstep, each with its own reference, TP and gains.

    The physics of all B arms advances by one ``pinocchio.abaInParallel`` call per substep;
    kinematics, Eq. (8) and Eq. (10) are vectorised over the batch. Each execution's numbers
    are the same as when it runs alone (``execute`` is this function with B = 1).

    Args:
        q0: initial joint angles [rad], (n,) for all or (B, n), one each.
        references: B trajectories with the same number of samples K.
        tau_f: feed-forward torques [N m], shape (B, K, n).
        gains: B gain sets. walls: B optional walls (None: no walls at all).
        tp: as for :func:`execute`. joint_paths: B joint paths, or None (as for :func:`execute`).
    """
    steps = execute_batch_stepwise(arm, q0, references, tau_f, gains, sim, walls, tp, joint_paths)
    while True:
        try:
            next(steps)
        except StopIteration as finished:
            return finished.value


def execute_batch_stepwise(
    arm: PlanarArm,
    q0: np.ndarray,
    references: Sequence[Trajectory],
    tau_f: np.ndarray,
    gains: Sequence[Gains],
    sim: SimParams | None = None,
    walls: Sequence[Wall | None] | None = None,
    tp: TPParams | None = None,
    joint_paths: Sequence[JointPath] | None = None,
) -> Generator[int, None, list[Execution]]:
    """:func:`execute_batch` one control step at a time: a generator that yields the number of
    control steps done after each one and returns the executions (``StopIteration.value``).

    A caller can interleave other work between two steps (the lab's engine applies commands
    there), as long as it leaves the arguments alone; ``arm.data`` may be used meanwhile, since
    every step recomputes what it needs from its own state.
    """
    sim = sim or SimParams()
    B, n, h = len(references), arm.n, sim.h
    K = references[0].n_samples
    for r in references:
        if abs(r.dt - sim.dt) > 1e-12 or r.n_samples != K:
            raise ParameterError(f"every reference needs step {sim.dt} s and {K} samples")
    if tau_f.shape != (B, K, n) or len(gains) != B:
        raise ParameterError(f"tau_f must have shape {(B, K, n)} and gains {B} entries")
    walls = list(walls) if walls is not None else [None] * B
    g = BatchGains.stack(gains)
    tp = tp or TPParams()
    alpha_t, beta_t = tp.alpha_t, tp.beta_t
    paths = list(joint_paths) if joint_paths is not None else []
    if joint_paths is not None and (len(paths) != B or any(p.q.shape != (K, n) for p in paths)):
        raise ParameterError(f"joint_paths must be {B} paths of shape {(K, n)}")
    null_learning = None
    if paths and tp.learn_null_space and tp.learning_error == "eq10":  # the inverse error has its own
        # the null space learns at the rate the task space does relative to its feedback (departure);
        # without task feedback (Kp or Kd = 0) that ratio is undefined and the task's own rate applies
        null_learning = (_rate(alpha_t, g.kq, g.kp), _rate(beta_t, g.kn, g.kd))
    q_path = np.stack([p.q for p in paths]) if paths else None
    v_path = np.stack([p.v for p in paths]) if paths else None
    inverse = None  # for the default learning error (cmp.torque_primitive, 1): (M(q_d), q_d'(t + dt)) per path
    if paths and tp.learning_error == "inverse":
        M_path = np.stack([_inertia(p, arm) for p in paths])
        v_next = np.stack([np.vstack([p.v[1:], p.v[-1:] + sim.dt * p.a[-1:]]) for p in paths])
        inverse = (M_path, v_next)
    y_ref = np.stack([r.y for r in references])
    yd_ref = np.stack([r.yd for r in references])
    ydd_ref = np.stack([r.ydd for r in references])
    rec = {k: np.zeros((B, K, n)) for k in ("q", "v", "a", "tau", "e_learn")}
    rec.update({k: np.zeros((B, K, 2)) for k in ("y", "yd", "force")})
    q0 = np.asarray(q0, float)
    q0 = np.tile(q0, (B, 1)) if q0.ndim == 1 else q0  # one start for all, or one each: (B, n)
    if q0.shape != (B, n):
        raise ParameterError(f"q0 must have shape {(n,)} or {(B, n)}, got {q0.shape}")
    # (n, B) in column-major order: Pinocchio's batch layout, and every column contiguous
    q = np.asfortranarray(q0.T)
    v, a, dv = (np.zeros((n, B), order="F") for _ in range(3))
    v[:] = start_velocities(arm, q0, yd_ref[:, 0], v_path[:, 0] if v_path is not None else None).T
    y_rec, yd_rec, q_rec, v_rec, a_rec = rec["y"], rec["yd"], rec["q"], rec["v"], rec["a"]
    tau_rec, e_rec, f_rec = rec["tau"], rec["e_learn"], rec["force"]
    v_max, tau_max = sim.max_joint_speed, sim.max_torque
    J, y, y_dd, zero_q = np.zeros((B, 2, n)), np.zeros((B, 2)), np.zeros((B, 2)), np.zeros((B, n))
    model, data, pool = arm.model, arm.data, arm.model_pool(B)
    alive, k_end = np.ones(B, bool), np.full(B, K)
    reasons: list[str | None] = [None] * B
    impulse = np.zeros(B)
    with_ki, with_walls = bool(np.any(g.ki)), any(w is not None for w in walls)
    all_alive = True
    for k in range(K):
        for b in range(B):
            J[b] = pin.computeFrameJacobian(model, data, q[:, b], arm.ee, _LWA)[:2]
            y[b] = pin.updateFramePlacement(model, data, arm.ee).translation[:2]
        vb = v.T
        yd = (J @ vb[..., None])[..., 0]
        e, e_d = y_ref[:, k] - y, yd_ref[:, k] - yd
        if with_ki:  # measured task acceleration J a + J' v of the last ABA step
            y_dd = np.array([arm.task_acceleration(q[:, b], v[:, b], a[:, b]) for b in range(B)])
        if q_path is not None and v_path is not None:
            dq, dv = q_path[:, k] - q.T, v_path[:, k] - vb
        else:
            dq, dv = zero_q, -vb
        tau, e_rec[:, k] = control_and_learning_errors(  # Eqs. (8) and (10)
            J, e, e_d, ydd_ref[:, k] - y_dd, dq, dv, tau_f[:, k], g, alpha_t, beta_t, null_learning
        )
        if not all_alive:
            tau[~alive] = 0.0
        y_rec[:, k], yd_rec[:, k], q_rec[:, k], v_rec[:, k], tau_rec[:, k] = y, yd, q.T, vb, tau
        tau_cols = np.asfortranarray(tau.T)
        v_before = vb.copy() if inverse is not None else None
        for sub in range(sim.substeps):
            total = tau_cols
            if with_walls:
                total = tau_cols.copy(order="F")
                tips = arm.points_along(q.T)[:, 1:]  # (B, n, 2), all at once: most are far from their wall
                for b, wall in enumerate(walls):
                    if wall is not None and alive[b] and not np.all(wall.signed_distance(tips[b]) > 0):
                        tau_c, F = _contact(arm, wall, q[:, b], v[:, b])
                        total[:, b] += tau_c
                        f_rec[b, k] += F / sim.substeps
                        impulse[b] += float(np.hypot(*F)) * h
            pin.abaInParallel(1, pool, q, v, total, a)
            if sub == 0:
                a_rec[:, k] = a.T
            v += h * a  # semi-implicit Euler, in place
            q += h * v
        if inverse is not None and v_path is not None and v_before is not None:
            # the torque this step lacked: its feedback plus the model's inertia times the step's
            # mean acceleration error (the velocity change it missed over dt)
            M_k, vd_next = inverse[0][:, k], inverse[1][:, k]
            acc_error = ((vd_next - v_path[:, k]) - (v.T - v_before)) / sim.dt
            e_rec[:, k] = tau - tau_f[:, k] + (M_k @ acc_error[..., None])[..., 0]  # learning error
        # NaN fails every comparison, so non-finite states are caught here too
        if not (np.abs(v).max() <= v_max and np.abs(tau).max() <= tau_max):
            ok = (np.abs(v).max(axis=0) <= v_max) & (np.abs(tau).max(axis=1) <= tau_max)
            all_alive = False
            for b in map(int, np.flatnonzero(alive & ~ok)):
                reason = _divergence(v[:, b], tau[b], sim) or "non-finite state"
                reasons[b], k_end[b], alive[b] = f"{reason} at t = {k * sim.dt:.2f} s", k + 1, False
                q[:, b], v[:, b] = q0[b], 0.0  # park it: finite, no longer recorded
            if not alive.any():
                break
        yield k + 1
    q_end = q.T.copy()  # a diverged execution's is its parked start, never read
    out = []
    for b, r in enumerate(references):
        s = slice(0, int(k_end[b]))
        out.append(
            Execution(
                t=r.t[s].copy(),
                y_d=r.y[s].copy(),
                y=rec["y"][b, s],
                yd_d=r.yd[s].copy(),
                yd=rec["yd"][b, s],
                q=rec["q"][b, s],
                v=rec["v"][b, s],
                a=rec["a"][b, s],
                tau=rec["tau"][b, s],
                tau_f=np.array(tau_f[b, s]),
                e_learn=rec["e_learn"][b, s],
                force=rec["force"][b, s],
                impulse=float(impulse[b]),
                diverged=reasons[b],
                q_end=q_end[b].copy(),
            )
        )
    return out


def _inertia(path: JointPath, arm: PlanarArm) -> np.ndarray:
    """The learner's model inertia along ``path``: its own, or (a path made without) ``arm``'s."""
    inertia = path.inertia if path.inertia is not None else path.with_inertia(arm).inertia
    assert inertia is not None
    return inertia


def _rate(task_rate: float, null_gain: np.ndarray, task_gain: np.ndarray) -> np.ndarray:
    """task_rate x null_gain / task_gain, or task_rate where task_gain is 0; shape (B, 1)."""
    safe = np.where(task_gain > 0, task_gain, 1.0)
    return np.where(task_gain > 0, task_rate * null_gain / safe, task_rate)


def _divergence(v: np.ndarray, tau: np.ndarray, sim: SimParams) -> str | None:
    """Why a state counts as diverged, or None."""
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(tau))):
        return "non-finite state"
    if np.abs(v).max() > sim.max_joint_speed:
        return f"joint speed {np.abs(v).max():.3g} rad/s > {sim.max_joint_speed:g}"
    if np.abs(tau).max() > sim.max_torque:
        return f"torque {np.abs(tau).max():.3g} N m > {sim.max_torque:g}"
    return None


__all__ = ["SimParams", "execute", "execute_batch", "execute_batch_stepwise"]
