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

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from cmp.arm import PlanarArm
from cmp.contact import Wall
from cmp.controller import Gains
from cmp.errors import ParameterError
from cmp.periodic_dmp import PeriodicDMP
from cmp.simulation import Execution, SimParams, execute, execute_batch
from cmp.torque_primitive import TorquePrimitive, TPParams, secant_gain


@dataclass(frozen=True)
class CMPParams:
    """Everything that shapes execution and learning besides the DMP and the arm."""

    gains: Gains = field(default_factory=Gains)  # Eq. (8)
    tp: TPParams = field(default_factory=TPParams)  # Eqs. (9)-(10)
    sim: SimParams = field(default_factory=SimParams)


@dataclass(frozen=True, eq=False)
class LearningState:
    """What a CMP's learning carries from one execution to the next besides the TP's regression
    (weights and covariances, :meth:`cmp.torque_primitive.TorquePrimitive.set_state`).

    gain: the learning gain of the next update of Eqs. (5)-(6) [-], adapted by
    :func:`cmp.torque_primitive.secant_gain`. last_error: the errors of Eq. (10) of the last
    execution learned from, (K, n), which the next adaptation compares with; None when there is
    none (a fresh CMP, or the last one was cut short). The array is a read-only copy.
    """

    gain: float = 1.0
    last_error: np.ndarray | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.gain) and self.gain > 0):
            raise ParameterError(f"learning gain must be finite and positive, got {self.gain!r}")
        object.__setattr__(self, "gain", float(self.gain))
        if self.last_error is not None:
            e = np.array(self.last_error, dtype=float)
            if e.ndim != 2 or not np.all(np.isfinite(e)):
                raise ParameterError(f"last_error must be a finite (K, n) array, got shape {e.shape}")
            e.setflags(write=False)
            object.__setattr__(self, "last_error", e)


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
        self._psi_lead = basis.activations(self.phi - dmp.omega * self.tp.params.lead)
        self.learning_gain = 1.0  # adapted by secant_gain when tp.params.adaptive_gain
        self._last_error: np.ndarray | None = None  # Eq. (10) errors of the last learned execution

    def feedforward(self) -> np.ndarray:
        """tau_f(phi) of Eq. (9) at every control step [N m], shape (K, n)."""
        return self._psi_norm @ self.tp.w  # Eq. (9)

    def execute(
        self, arm: PlanarArm, q0: np.ndarray, wall: Wall | None = None, gains: Gains | None = None, use_tp: bool = True
    ) -> Execution:
        """One execution from (q0, 0) without learning."""
        tau_f = self.feedforward() if use_tp else np.zeros((len(self.phi), arm.n))
        p = self.tp.params
        return execute(
            arm, q0, self.reference, tau_f, gains or self.params.gains, self.params.sim, wall, (p.alpha_t, p.beta_t)
        )

    def learn(self, execution: Execution) -> None:
        """Feed an execution's errors of Eq. (10) into the TP (Eqs. 5-6), with the phase lead
        and, if enabled, the adapted learning gain (:func:`cmp.torque_primitive.secant_gain`)."""
        e = execution.e_learn
        full = len(e) == len(self.phi)
        p = self.tp.params
        if p.adaptive_gain and full and self._last_error is not None:
            self.learning_gain = secant_gain(self.learning_gain, self._last_error, e, p.gain_bounds)
        self._last_error = e if full else None
        self.tp.update(self._psi_lead[: len(e)], e, self.dmp.omega, self.learning_gain)  # Eqs. (5)-(6)

    def reset_learning_gain(self) -> None:
        """Forget the gain adaptation (after the task or the gains changed)."""
        self.learning_gain, self._last_error = 1.0, None

    def learning_state(self) -> LearningState:
        """A frozen copy of the learning gain and the last errors of Eq. (10)."""
        return LearningState(self.learning_gain, self._last_error)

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

    def iterate(self, arm: PlanarArm, q0: np.ndarray, wall: Wall | None = None) -> Execution:
        """Execute, then learn from it unless it diverged."""
        ex = self.execute(arm, q0, wall)
        if ex.diverged is None:
            self.learn(ex)
        return ex


def iterate_batch(
    primitives: Sequence[CompliantMovementPrimitive],
    arm: PlanarArm,
    q0: np.ndarray,
    walls: Sequence[Wall | None] | None = None,
) -> list[Execution]:
    """Execute several CMPs (same period, step and learning gains) in one batch, then let each learn.

    The same numbers as calling :meth:`CompliantMovementPrimitive.iterate` on each in turn.
    """
    if not primitives:
        return []
    p0 = primitives[0].params
    tau_f = np.stack([c.feedforward() for c in primitives])
    gains = [c.params.gains for c in primitives]
    executions = execute_batch(
        arm, q0, [c.reference for c in primitives], tau_f, gains, p0.sim, walls, (p0.tp.alpha_t, p0.tp.beta_t)
    )
    for c, ex in zip(primitives, executions):
        if ex.diverged is None:
            c.learn(ex)
    return executions


def ideal_torques(arm: PlanarArm, execution: Execution) -> np.ndarray:
    """RNEA torques of the executed joint motion (q, q', q'') [N m], shape (K, n) (Fig. 2)."""
    return np.array([arm.inverse_dynamics(q, v, a) for q, v, a in zip(execution.q, execution.v, execution.a)])


def relative_rms(a: np.ndarray, b: np.ndarray) -> float:
    """RMS of (a - b) relative to the RMS of b, over all samples and joints."""
    return float(np.sqrt(np.mean((a - b) ** 2)) / max(np.sqrt(np.mean(b**2)), 1e-12))
