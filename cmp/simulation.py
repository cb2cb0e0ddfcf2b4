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

from cmp.contact import Wall
from cmp.controller import BatchController, BatchGains, Gains
from cmp.errors import ParameterError
from cmp.execution import Execution
from cmp.joint_path import JointPath
from cmp.params import bounded, check_bounds
from cmp.robot import Robot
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


def _contact(
    arm: Robot, wall: Wall, tips: np.ndarray, distance: np.ndarray, q: np.ndarray, v: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Joint torques and total force of the wall on the contact points (m, d) (:meth:`Robot.link_tips`)
    at their signed distances (m,) from it, at posture q moving with joint speeds v."""
    Js = arm.tip_jacobians_at(tips, q)  # (m, d, n)
    F = wall.force_at(distance, Js @ v)  # (m, d)
    return np.einsum("kij,ki->j", Js, F), F.sum(axis=0)


def _wall_groups(walls: Sequence[Wall | None]) -> list[tuple[Wall, np.ndarray]]:
    """Each wall of a batch with the arms (indices) that face it."""
    groups: dict[int, tuple[Wall, list[int]]] = {}
    for c, wall in enumerate(walls):
        if wall is not None:
            groups.setdefault(id(wall), (wall, []))[1].append(c)
    return [(wall, np.array(members)) for wall, members in groups.values()]


def start_velocities(arm: Robot, q0: np.ndarray, yd0: np.ndarray, path_v0: np.ndarray | None) -> np.ndarray:
    """Joint velocities an execution starts with [rad/s], (B, n): moving with its reference.

    ILC learns a repeated error only if every trial starts in the same state as its reference
    (the identical initial condition, Arimoto et al. 1984); a periodic movement in its rhythm
    passes phase 0 at the reference's velocity. So an execution starts at (q0, q_d'(0)): the
    joint path's velocity where there is one (``path_v0``, (B, n)), else the least-squares joint
    velocity of y_d'(0) (``yd0``, (B, d)). The paper's reaches start at rest (y_d'(0) = 0), so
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
    arm: Robot,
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
        reference: desired y_d, y_d', y_d'' at the control step, shape (K, d) each.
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
    arm: Robot,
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
    arm: Robot,
    q0: np.ndarray,
    references: Sequence[Trajectory],
    tau_f: np.ndarray,
    gains: Sequence[Gains],
    sim: SimParams | None = None,
    walls: Sequence[Wall | None] | None = None,
    tp: TPParams | None = None,
    joint_paths: Sequence[JointPath] | None = None,
    rms_limit: float | None = None,
) -> Generator[int, None, list[Execution]]:
    """:func:`execute_batch` one control step at a time: a generator that yields the number of
    control steps done after each one and returns the executions (``StopIteration.value``).

    A caller can interleave other work between two steps (the lab's engine applies commands
    there), as long as it leaves the arguments alone; ``arm.data`` may be used meanwhile, since
    every step recomputes what it needs from its own state.

    rms_limit [m]: for a search that only asks whether an execution's RMS tracking error stays
    within it. An execution whose squared errors so far already sum past what that RMS allows
    over the whole movement stops there, with ``diverged`` saying so (an RMS of the full run
    could only be larger). A stopped execution, diverged or not, costs nothing more: it leaves
    the batch.
    """
    sim = sim or SimParams()
    B, n, d, h = len(references), arm.n, arm.d, sim.h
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
    inverse = None  # for the default learning error (cmp.torque_primitive, 1): M(q_d) and q_d'(t + dt) - q_d'(t)
    if paths and tp.learning_error == "inverse":
        M_path = np.stack([_inertia(p, arm) for p in paths])
        v_next = np.stack([np.vstack([p.v[1:], p.v[-1:] + sim.dt * p.a[-1:]]) for p in paths])
        inverse = list(zip(M_path, v_next - np.stack([p.v for p in paths])))
    # time-major references and records, each value with its rate in one (2, ...) pair: a control
    # step reads and writes whole blocks, and each pair is one numpy operation
    task_ref = np.stack([np.stack([r.y, r.yd], axis=1) for r in references], axis=2)  # (K, 2, B, d)
    ydd_ref = np.stack([r.ydd for r in references], axis=1)
    tau_f_ref = np.ascontiguousarray(tau_f.swapaxes(0, 1))
    joint_ref = np.stack([np.stack([p.q, p.v], axis=1) for p in paths], axis=2) if paths else None  # (K, 2, B, n)
    compensate, gravity = arm.compensates_gravity, arm.gravity_torques
    rec = {k: np.zeros((K, B, n)) for k in ("a", "tau", "e_learn", "tau_g")}
    rec["force"] = np.zeros((K, B, d))
    task_rec, joint_rec = np.zeros((K, 2, B, d)), np.zeros((K, 2, B, n))  # (y, y'), (q, q')
    q0 = np.asarray(q0, float)
    q0 = np.tile(q0, (B, 1)) if q0.ndim == 1 else q0  # one start for all, or one each: (B, n)
    if q0.shape != (B, n):
        raise ParameterError(f"q0 must have shape {(n,)} or {(B, n)}, got {q0.shape}")
    if rms_limit is not None and not (np.isfinite(rms_limit) and rms_limit >= 0):
        raise ParameterError(f"rms_limit must be finite and >= 0 m, got {rms_limit!r}")
    # the state (q, q') as (2, B, n): q = state[0].T is (n, B) in column-major order, Pinocchio's
    # batch layout with every column contiguous, and so is v
    state = np.zeros((2, B, n))
    state[0] = q0
    state[1] = start_velocities(arm, q0, task_ref[0, 1], joint_ref[0, 1] if joint_ref is not None else None)
    q, v = state[0].T, state[1].T
    a = np.zeros((n, B), order="F")
    a_rec, tau_rec, e_rec, f_rec, g_rec = rec["a"], rec["tau"], rec["e_learn"], rec["force"], rec["tau_g"]
    v_max, tau_max = sim.max_joint_speed, sim.max_torque
    # a squared-error sum above this is sure to give an RMS above rms_limit (rounding is ~1e-13 of it)
    sq_limit = np.inf if rms_limit is None else K * rms_limit**2 * (1 + 1e-9)
    sq_error = np.zeros(B)  # of the running arms
    q_end, v_end = q0.copy(), np.zeros((B, n))  # the state after each execution's last step
    control = BatchController(g, B, d, n, alpha_t, beta_t, null_learning, inverse is None)  # Eqs. (8), (10)
    task, y_dd, tau_g = np.zeros((2, B, d)), np.zeros((B, d)), np.zeros((B, n))  # task: (y, y')
    limit = arm.effort_limit
    limited = bool(np.any(np.isfinite(limit)))
    clipped = np.zeros(B, int)  # control steps at which a torque was clipped to its limit
    model, data, pool, ee = arm.model, arm.data, arm.model_pool(B), arm.ee
    frame_jacobian, frame_placement, aba = pin.computeFrameJacobian, pin.updateFramePlacement, pin.abaInParallel
    add, mul, sub, matmul = np.add, np.multiply, np.subtract, np.matmul
    step = np.zeros((n, B), order="F")  # h a, then h v, of a physics step
    v_abs, tau_abs = np.zeros((n, B), order="F"), np.zeros((B, n))
    k_end = np.full(B, K)
    reasons: list[str | None] = [None] * B
    impulse = np.zeros(B)
    with_ki, with_walls, substeps = bool(np.any(g.ki)), any(w is not None for w in walls), sim.substeps
    wall_groups = _wall_groups(walls)
    # conservative advancement (Mirtich 1996): a lower bound on each arm's distance to its wall,
    # lowered every physics step by how far its contact points can have moved; only an arm whose
    # bound reaches 0 is checked (and the bound made exact), so an arm far from its wall costs
    # nothing there, and every contact happens where checking every step would find it
    clearance = np.array([-np.inf if w is not None else np.inf for w in walls])
    reach_step = h * (1 + 1e-9) * arm.contact_reach  # [m per rad/s], rounding inflated away
    # the arms still running: columns of q, v, a and rows of every per-arm array below. An arm that
    # stops (diverged, or sure to miss rms_limit) is dropped from them, so it costs nothing more
    arms = np.arange(B)
    rows: slice | np.ndarray = slice(None)  # the running arms' columns in the records
    columns = list(state[0])  # views, valid while q is updated in place
    y, yd3 = task[0], task[1][..., None]  # y, and y' as (B, d, 1), where J q' is written
    for k in range(K):
        J, errors, joint_errors = control.J, control.errors, control.joint_errors
        for c, q_c in enumerate(columns):
            J[c] = frame_jacobian(model, data, q_c, ee, _LWA)[:d]
            y[c] = frame_placement(model, data, ee).translation[:d]
            if compensate:
                tau_g[c] = gravity(q_c)
        vb = state[1]
        matmul(J, vb[..., None], out=yd3)  # y' = J q'
        sub(task_ref[k], task, out=errors)  # (e, e')
        e_dd = ydd_ref[k]  # unused without Ki
        if with_ki:  # measured task acceleration J a + J' v of the last ABA step
            y_dd[:] = [arm.task_acceleration(q[:, c], v[:, c], a[:, c]) for c in range(len(arms))]
            e_dd = e_dd - y_dd
        if joint_ref is not None:
            sub(joint_ref[k], state, out=joint_errors)  # (q_d - q, q_d' - q')
        else:  # q_d - q stays 0
            np.negative(vb, out=joint_errors[1])
        tau, e_learn = control(e_dd, tau_f_ref[k])
        if e_learn is not None:
            e_rec[k, rows] = e_learn
        task_rec[k][:, rows], joint_rec[k][:, rows], tau_rec[k, rows] = task, state, tau
        applied = tau
        if compensate:
            g_rec[k, rows] = tau_g
            applied = tau + tau_g
        if limited:  # the URDF's effort limits: what the motors cannot give is clipped, and counted
            over = np.any(np.abs(applied) > limit, axis=1)
            if over.any():
                clipped[arms[over]] += 1
                applied = np.clip(applied, -limit, limit)
        tau_cols = np.asfortranarray(applied.T)
        if with_walls:
            for sub_step in range(substeps):
                total = tau_cols  # copied when a wall pushes
                near = ~(clearance > 0)  # the arms that may touch their wall now (NaN: may)
                if near.any():
                    for wall, members in wall_groups:
                        check = members[near[members]]
                        if not check.size:
                            continue
                        tips = arm.link_tips(state[0][check])  # (m, points, d), one wall's arms at once
                        distance = wall.signed_distance(tips)  # (m, points)
                        clearance[check] = distance.min(axis=1) - _CLEARANCE_SLACK
                        for i in np.flatnonzero(~(distance > 0).all(axis=1)).tolist():  # the arms touching it
                            c = check[i]
                            if total is tau_cols:
                                total = tau_cols.copy(order="F")
                            tau_c, F = _contact(arm, wall, tips[i], distance[i], q[:, c], v[:, c])
                            total[:, c] += tau_c
                            f_rec[k, arms[c]] += F / substeps
                            impulse[arms[c]] += _magnitude(F) * h
                aba(1, pool, q, v, total, a)  # a pool larger than the batch uses its first datas
                if sub_step == 0:
                    a_rec[k, rows] = a.T
                add(v, mul(a, h, out=step), out=v)  # semi-implicit Euler, in place
                add(q, mul(v, h, out=step), out=q)
                # q moved by h q' along a line in joint space: no contact point by more than h R.|q'|
                clearance -= matmul(reach_step, np.abs(v, out=v_abs))
        else:
            aba(1, pool, q, v, tau_cols, a)
            a_rec[k, rows] = a.T
            add(v, mul(a, h, out=step), out=v)  # semi-implicit Euler, in place
            add(q, mul(v, h, out=step), out=q)
            for _ in range(substeps - 1):
                aba(1, pool, q, v, tau_cols, a)
                add(v, mul(a, h, out=step), out=v)
                add(q, mul(v, h, out=step), out=q)
        missing = False
        if rms_limit is not None:
            e = errors[0]
            sq_error += e[:, 0] ** 2 + e[:, 1] ** 2 if d == 2 else np.einsum("bi,bi->b", e, e)
            missing = bool(sq_error.max() > sq_limit)
        # NaN fails every comparison, so non-finite states are caught here too
        if missing or not (_max(np.abs(v, out=v_abs)) <= v_max and _max(np.abs(tau, out=tau_abs)) <= tau_max):
            ok = (np.abs(v).max(axis=0) <= v_max) & (np.abs(tau).max(axis=1) <= tau_max)
            missed = sq_error > sq_limit
            for c in map(int, np.flatnonzero(~ok | missed)):
                reason = (_divergence(v[:, c], tau[c], sim) or "non-finite state") if not ok[c] else None
                reason = reason or f"RMS error over the movement sure to exceed {rms_limit:.3g} m"
                reasons[arms[c]], k_end[arms[c]] = f"{reason} at t = {k * sim.dt:.2f} s", k + 1
                q_end[arms[c]], v_end[arms[c]] = q[:, c], v[:, c]
            keep = ok & ~missed
            arms = arms[keep]
            if not arms.size:
                break
            rows = arms
            sq_error = sq_error[keep]
            state, a = state[:, keep], np.asfortranarray(a[:, keep])
            q, v = state[0].T, state[1].T
            step, v_abs, tau_abs = step[:, keep], v_abs[:, keep], tau_abs[keep]
            columns = list(state[0])
            control = control.keep(keep)
            task, y_dd, tau_g = task[:, keep], y_dd[keep], tau_g[keep]
            y, yd3 = task[0], task[1][..., None]
            task_ref, ydd_ref, tau_f_ref = task_ref[:, :, keep], ydd_ref[:, keep], tau_f_ref[:, keep]
            walls = [w for w, kept in zip(walls, keep) if kept]
            wall_groups = _wall_groups(walls)
            clearance = clearance[keep]
            if joint_ref is not None:
                joint_ref = joint_ref[:, :, keep]
        yield k + 1
    rec["y"], rec["yd"] = task_rec[:, 0], task_rec[:, 1]
    rec["q"], rec["v"] = joint_rec[:, 0], joint_rec[:, 1]
    if arms.size:
        q_end[arms] = q.T
        v_end[arms] = v.T
    if inverse is not None:
        for b in range(B):  # the torque each step lacked, from the records, all steps at once
            _lacked(e_rec[: k_end[b], b], tau_rec[:, b], tau_f[b], rec["v"][:, b], v_end[b], *inverse[b], sim.dt)
    out = []
    for b, r in enumerate(references):
        s = slice(0, int(k_end[b]))
        of = {name: np.ascontiguousarray(x[s, b]) for name, x in rec.items()}
        out.append(
            Execution(
                t=r.t[s].copy(),
                y_d=r.y[s].copy(),
                y=of["y"],
                yd_d=r.yd[s].copy(),
                yd=of["yd"],
                q=of["q"],
                v=of["v"],
                a=of["a"],
                tau=of["tau"],
                tau_f=np.array(tau_f[b, s]),
                e_learn=of["e_learn"],
                force=of["force"],
                impulse=float(impulse[b]),
                diverged=reasons[b],
                q_end=q_end[b].copy(),
                tau_g=of["tau_g"] if compensate else None,
                clipped=int(clipped[b]),
            )
        )
    return out


_CLEARANCE_SLACK = 1e-9
"""[m] taken off every computed distance of the conservative advancement: a bound above 0 then
holds however the distances of later steps round (their rounding is ~1e-16 m)."""


def _magnitude(F: np.ndarray) -> float:
    """|F| of one force (2,) or (3,) (np.hypot for the planar arm's, as its numbers always were)."""
    return float(np.hypot(*F)) if len(F) == 2 else float(np.sqrt(F @ F))


def _max(x: np.ndarray) -> float:
    """x.max() without the method's Python wrapper (NaN propagates the same)."""
    return _MAXIMUM_REDUCE(x, axis=None)


_MAXIMUM_REDUCE = np.maximum.reduce


def _lacked(
    out: np.ndarray,
    tau: np.ndarray,
    tau_f: np.ndarray,
    v: np.ndarray,
    v_last: np.ndarray,
    M: np.ndarray,
    dv_d: np.ndarray,
    dt: float,
) -> None:
    """The default learning error (:mod:`cmp.torque_primitive`, 1) of one execution's K recorded
    steps into out (K, n): the torque each step lacked, its feedback tau - tau_f plus the model's
    inertia M(q_d) times the step's mean acceleration error, the velocity change it missed over dt,
    (q_d'(t + dt) - q_d'(t)) - (q'(t + dt) - q'(t)). v: the recorded q' (>= K, n) and v_last the
    speeds after step K; M (>= K, n, n) and dv_d (>= K, n) along the path."""
    K = len(out)
    v_next = np.concatenate([v[1:K], v_last[None]])
    acc_error = (dv_d[:K] - (v_next - v[:K])) / dt
    out[:] = tau[:K] - tau_f[:K] + (M[:K] @ acc_error[..., None])[..., 0]  # learning error


def _inertia(path: JointPath, arm: Robot) -> np.ndarray:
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
