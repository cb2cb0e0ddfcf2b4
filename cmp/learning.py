"""A Compliant Movement Primitive (Eq. 1) and its learning by repetition.

A CMP h(t) = [y_d'', y_d', y_d, tau_f] (Eq. 1) pairs a periodic DMP (the kinematics) with a
torque primitive per joint (the task dynamics). Learning executes the movement from the same
initial state under the low-gain controller of Eq. (8), then feeds the recorded errors of
Eq. (10) into the TP (Eqs. 5-6, 9), and repeats (Sec. 3: "learning ... after each iteration").

Everything that is the same in every iteration is computed once: the DMP reference at the
control step, the phase of every sample and the kernel activations there, so that the TP
along a whole execution is one matrix product.
"""

from __future__ import annotations

from collections.abc import Generator, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from cmp.contact import Wall
from cmp.controller import Gains
from cmp.errors import ParameterError
from cmp.execution import Execution
from cmp.joint_path import JointPath, PostureParams, interpolate, resolve, resolve_batch
from cmp.periodic_dmp import PeriodicDMP
from cmp.robot import Robot
from cmp.simulation import SimParams, execute, execute_batch_stepwise
from cmp.torque_primitive import TorquePrimitive, TPParams, lead_step, secant_gain


@dataclass(frozen=True)
class CMPParams:
    """Everything that shapes execution and learning besides the DMP and the arm."""

    gains: Gains = field(default_factory=Gains)  # Eq. (8)
    tp: TPParams = field(default_factory=TPParams)  # Eqs. (9)-(10)
    sim: SimParams = field(default_factory=SimParams)
    posture: PostureParams | None = field(default_factory=PostureParams)  # None: Eq. (8) as printed


@dataclass(frozen=True, eq=False)
class LearningState:
    """What a CMP's learning carries from one execution to the next besides the TP's regression
    (weights and covariances, :meth:`cmp.torque_primitive.TorquePrimitive.set_state`).

    gain: the learning gain of the next update of Eqs. (5)-(6) [-], adapted by
    :func:`cmp.torque_primitive.secant_gain`. last_error: the errors of Eq. (10) of the last
    execution learned from, (K, n), which the next adaptation compares with; None when there is
    none (a fresh CMP, or the last one was cut short). The array is a read-only copy.
    lead: the phase lead of the next update [s], adapted by :func:`cmp.torque_primitive.lead_step`;
    None: the TP's initial ``lead``.
    """

    gain: float = 1.0
    last_error: np.ndarray | None = None
    lead: float | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.gain) and self.gain > 0):
            raise ParameterError(f"learning gain must be finite and positive, got {self.gain!r}")
        object.__setattr__(self, "gain", float(self.gain))
        if self.lead is not None:
            if not (np.isfinite(self.lead) and 0.0 <= self.lead <= 1.0):
                raise ParameterError(f"lead must be finite and in [0, 1] s, got {self.lead!r}")
            object.__setattr__(self, "lead", float(self.lead))
        if self.last_error is not None:
            e = np.array(self.last_error, dtype=float)
            if e.ndim != 2 or not np.all(np.isfinite(e)):
                raise ParameterError(f"last_error must be a finite (K, n) array, got shape {e.shape}")
            e.setflags(write=False)
            object.__setattr__(self, "last_error", e)


@dataclass(frozen=True)
class _Update:
    """One TP update, enough to make it again (:meth:`CompliantMovementPrimitive.retreat`): the
    weights and covariances before it, the activations and errors it used, and its gain."""

    w: np.ndarray
    P: np.ndarray
    psi: np.ndarray
    e: np.ndarray
    gain: float


class CompliantMovementPrimitive:
    """One task's CMP: its DMP, its TP, and the precomputed reference along one period."""

    def __init__(
        self, dmp: PeriodicDMP, n_joints: int, params: CMPParams | None = None, tp: TorquePrimitive | None = None
    ):
        params = params or CMPParams()
        self.tp = tp or TorquePrimitive(n_joints, params.tp)
        self.params = replace(params, tp=self.tp.params)  # one source of truth: a given TP's own params
        self.dmp = dmp
        dt = self.params.sim.dt
        n_samples = int(round(dmp.period / dt))
        self.reference = dmp.rollout(dt, n_samples)
        self.phi = dmp.omega * self.reference.t
        basis = self.tp.params.basis
        self._psi_norm = basis.normalized_activations(self.phi)  # Eq. (9) along the period
        self.lead = self.tp.params.lead  # [s], adapted by lead_step when tp.params.adaptive_lead
        self._psi_lead = self._activations_at_lead()
        self.learning_gain = self.tp.params.initial_gain  # adapted by secant_gain when tp.params.adaptive_gain
        self._last_error: np.ndarray | None = None  # Eq. (10) errors of the last learned execution
        self._paths: dict[tuple, JointPath] = {}
        self._shared_paths: dict[tuple, JointPath] = {}  # another CMP's, the same kinematics (feedback_only)
        self._undo: _Update | None = None  # the last update, for :meth:`retreat`

    def feedforward(self) -> np.ndarray:
        """tau_f(phi) of Eq. (9) at every control step [N m], shape (K, n)."""
        return self._psi_norm @ self.tp.w  # Eq. (9)

    def weights_feedforward(self, w: np.ndarray) -> np.ndarray:
        """tau_f of Eq. (9) at every control step for TP weights w (N, n) [N m], shape (K, n)."""
        return self._psi_norm @ np.asarray(w, float)  # Eq. (9)

    def tp_weights_for(self, torques: np.ndarray) -> np.ndarray:
        """The TP weights (N, n) whose tau_f of Eq. (9) along the period is nearest ``torques``
        (K, n) [N m] in least squares: a torque profile (a model's inverse dynamics, say) as a TP."""
        torques = np.asarray(torques, float)
        if torques.shape != (len(self.phi), self.tp.n_joints):
            raise ParameterError(f"torques must have shape {(len(self.phi), self.tp.n_joints)}, got {torques.shape}")
        return np.linalg.lstsq(self._psi_norm, torques, rcond=None)[0]

    def joint_path(self, arm: Robot, q0: np.ndarray) -> JointPath | None:
        """The joint path of :mod:`cmp.joint_path` that realises the DMP's y_d from the rest
        posture q0 (None without a posture, ``params.posture=None``). Computed once per
        kinematics and q0: it does not depend on the arm's inertia. It carries the inertia
        M(q_d) of the arm it was first computed for: the learner's model of the arm
        (:func:`cmp.simulation.execute_batch_stepwise`), which a later change of the arm's
        inertia or masses (the paper's "inertia x5") does not reach."""
        if self.params.posture is None:
            return None
        key = (arm.kinematics_key, np.asarray(q0, float).tobytes())
        if key not in self._paths:
            shared = self._shared_paths.get(key)
            self._paths[key] = (
                shared.with_inertia(arm) if shared is not None else self._resolve(arm, q0, self.params.posture)
            )
        return self._paths[key]

    def feedback_only(self, gains: Gains, sim: SimParams) -> CompliantMovementPrimitive:
        """A TP-less CMP on this one's DMP with the default posture, the given gains and control
        step: the high-gain baseline of :mod:`cmp.wall_test`. Where its joint paths are this
        CMP's (the same step and posture: they do not depend on the gains), it takes them
        instead of resolving them again, with M(q_d) of the arm it first runs on, as its own."""
        other = CompliantMovementPrimitive(self.dmp, self.tp.n_joints, CMPParams(gains=gains, sim=sim))
        if sim.dt == self.params.sim.dt and other.params.posture == self.params.posture:
            other._shared_paths = dict(self._paths)
        return other

    def _resolve(self, arm: Robot, q0: np.ndarray, posture: PostureParams) -> JointPath:
        """The joint path at the control step; a step finer than ``posture.max_step`` (the 1 kHz
        baseline) integrates at a multiple of it no coarser than that and interpolates."""
        ref, dt = self.reference, self.params.sim.dt
        factor = int(np.floor(posture.max_step / dt * (1 + 1e-9)))
        if factor <= 1:
            return resolve(arm, q0, ref, posture).with_inertia(arm)
        nodes = -(-(ref.n_samples - 1) // factor) + 1  # enough nodes to cover every fine sample
        coarse = resolve(arm, q0, self.dmp.rollout(dt * factor, nodes), posture)
        return interpolate(coarse, dt * factor, factor, ref.n_samples).with_inertia(arm)

    def execute(
        self, arm: Robot, q0: np.ndarray, wall: Wall | None = None, gains: Gains | None = None, use_tp: bool = True
    ) -> Execution:
        """One execution from q0, moving with the reference (at rest for a reach), without learning."""
        tau_f = self.feedforward() if use_tp else np.zeros((len(self.phi), arm.n))
        return execute(
            arm,
            q0,
            self.reference,
            tau_f,
            gains or self.params.gains,
            self.params.sim,
            wall,
            self.tp.params,
            self.joint_path(arm, q0),
        )

    def _activations_at_lead(self) -> np.ndarray:
        return self.tp.params.basis.activations(self.phi - self.dmp.omega * self.lead)

    def learn(self, execution: Execution) -> None:
        """Feed an execution's errors of Eq. (10) into the TP (Eqs. 5-6), with the phase lead
        and, if enabled, the adapted learning gain (:func:`cmp.torque_primitive.secant_gain`)
        and lead (:func:`cmp.torque_primitive.lead_step`), both judged on how the last update
        changed the error."""
        e = execution.e_learn
        full = len(e) == len(self.phi)
        p = self.tp.params
        if full and self._last_error is not None:
            if p.adaptive_gain:
                self.learning_gain = secant_gain(
                    self.learning_gain, self._last_error, e, p.gain_bounds, restart=p.initial_gain
                )
            if p.adaptive_lead:
                lead = lead_step(self.lead, self._last_error, e, self.params.sim.dt, p.lead_max)
                if lead != self.lead:
                    self.lead = lead
                    self._psi_lead = self._activations_at_lead()
        self._last_error = e if full else None
        reg = self.tp.regression
        self._undo = _Update(reg.w.copy(), reg.P.copy(), self._psi_lead[: len(e)], e, self.learning_gain)
        self.tp.update(self._undo.psi, e, self.dmp.omega, self.learning_gain)  # Eqs. (5)-(6)

    def retreat(self) -> bool:
        """The execution after the last update diverged: undo that update and make it again at
        half its gain (no lower than ``tp.params.gain_bounds[0]``). Backtracking, as a line
        search does when a step overshoots; called again, it halves again from the same point.

        A divergence is far outside the linear regime the learning error assumes (heavy links
        under gravity, an arm much lighter than the model), and learning from it is refused, so
        without this the same weights would execute, and diverge, at every iteration. False when
        there is no update to undo (none yet, or none since :meth:`restore_learning_state`).
        """
        u = self._undo
        if u is None:
            return False
        reg = self.tp.regression
        reg.w, reg.P = u.w.copy(), u.P.copy()
        gain = max(self.tp.params.gain_bounds[0], u.gain / 2.0)
        self._undo = replace(u, gain=gain)
        self.learning_gain, self._last_error = gain, u.e  # the next gain is judged against this update
        self.tp.update(u.psi, u.e, self.dmp.omega, gain)
        return True

    def learning_state(self) -> LearningState:
        """A frozen copy of the learning gain, the lead and the last errors of Eq. (10)."""
        return LearningState(self.learning_gain, self._last_error, self.lead)

    def restore_learning_state(self, state: LearningState) -> None:
        """Continue learning from ``state`` (from :meth:`learning_state`, of a CMP with the same
        period and joints): the next update is the one the saved CMP would have made.

        Raises ParameterError if the gain is outside ``tp.params.gain_bounds`` or the errors do not
        have this CMP's shape (K, n); nothing changes then.
        """
        lo, hi = self.tp.params.gain_bounds
        if not lo <= state.gain <= hi:
            raise ParameterError(f"learning gain {state.gain!r} is outside the bounds [{lo}, {hi}]")
        e = state.last_error
        shape = (len(self.phi), self.tp.n_joints)
        if e is not None and e.shape != shape:
            raise ParameterError(f"last_error must have shape {shape} (samples, joints), got {e.shape}")
        self.learning_gain, self._last_error = state.gain, e
        self._undo = None
        lead = self.tp.params.lead if state.lead is None else state.lead
        if lead != self.lead:
            self.lead = lead
            self._psi_lead = self._activations_at_lead()

    def iterate(self, arm: Robot, q0: np.ndarray, wall: Wall | None = None) -> Execution:
        """Execute, then learn from it, or :meth:`retreat` if it diverged."""
        ex = self.execute(arm, q0, wall)
        if ex.diverged is None:
            self.learn(ex)
        else:
            self.retreat()
        return ex


def batch_steps(
    primitives: Sequence[CompliantMovementPrimitive],
    arm: Robot,
    q0: np.ndarray,
    walls: Sequence[Wall | None] | None = None,
    gains: Sequence[Gains] | None = None,
    rms_limit: float | None = None,
) -> Generator[int, None, list[Execution]]:
    """One execution of each CMP (same period, step and TP parameters) as one batch, a control
    step at a time (:func:`cmp.simulation.execute_batch_stepwise`); nothing is learned.

    q0: (n,) for all or (B, n), one each. gains: one set per CMP (default: each CMP's own).
    rms_limit: stop an execution once it is sure to miss this RMS error [m] (as for
    :func:`~cmp.simulation.execute_batch_stepwise`).
    """
    p0 = primitives[0].params
    q0 = np.asarray(q0, float)
    q0s = np.tile(q0, (len(primitives), 1)) if q0.ndim == 1 else q0
    resolve_together(primitives, arm, q0s)
    paths = [c.joint_path(arm, q) for c, q in zip(primitives, q0s)]
    return execute_batch_stepwise(
        arm,
        q0s,
        [c.reference for c in primitives],
        np.stack([c.feedforward() for c in primitives]),
        list(gains) if gains is not None else [c.params.gains for c in primitives],
        p0.sim,
        walls,
        p0.tp,
        None if any(p is None for p in paths) else paths,  # type: ignore[arg-type]
        rms_limit,
    )


def resolve_together(primitives: Sequence[CompliantMovementPrimitive], arm: Robot, q0s: np.ndarray) -> None:
    """Resolve the joint paths that CMPs at their own control step do not have yet in one lockstep
    integration (:func:`cmp.joint_path.resolve_batch`): the paths each would resolve alone."""
    todo: dict[tuple, dict[tuple, tuple[CompliantMovementPrimitive, np.ndarray, tuple]]] = {}
    for c, q in zip(primitives, q0s):
        posture, dt = c.params.posture, c.params.sim.dt
        key = (arm.kinematics_key, np.asarray(q, float).tobytes())
        if posture is None or key in c._paths or key in c._shared_paths or posture.max_step / dt * (1 + 1e-9) >= 2:
            continue  # none wanted, known, shared, or integrated coarser and interpolated (CMP._resolve)
        todo.setdefault((posture, dt, c.reference.n_samples), {})[(id(c), key)] = (c, q, key)
    for (posture, _, _), unique in todo.items():
        group = list(unique.values())
        if len(group) < 2:
            continue  # one alone: joint_path resolves it
        refs, starts = [c.reference for c, _, _ in group], np.array([q for _, q, _ in group])
        for (c, _, key), path in zip(group, resolve_batch(arm, starts, refs, posture)):
            c._paths[key] = path.with_inertia(arm)


def drain(steps: Generator[int, None, list[Execution]]) -> list[Execution]:
    """Run a stepwise batch (:func:`batch_steps`) to its end and return its executions."""
    while True:
        try:
            next(steps)
        except StopIteration as finished:
            return finished.value


def iterate_batch(
    primitives: Sequence[CompliantMovementPrimitive],
    arm: Robot,
    q0: np.ndarray,
    walls: Sequence[Wall | None] | None = None,
) -> list[Execution]:
    """Execute several CMPs (same period, step and TP parameters) in one batch, then let each learn.

    The same numbers as calling :meth:`CompliantMovementPrimitive.iterate` on each in turn.
    """
    if not primitives:
        return []
    executions = drain(batch_steps(primitives, arm, q0, walls))
    for c, ex in zip(primitives, executions):
        if ex.diverged is None:
            c.learn(ex)
        else:
            c.retreat()
    return executions
