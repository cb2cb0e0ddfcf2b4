"""Statistical generalisation of CMPs: from learned CMPs of a task, the CMP of a new variation of it,
with a predictive uncertainty (the next step of [Petric2014]_ Sec. 1, as in [Denisa2016]_).

    samples (query_i, DMP_i, TP_i)  ->  model (:mod:`cmp.task_regression`)  ->  query -> DMP, TP +- std

**What is regressed.** A query is the task's parameters: the target position (d,) and, when the
samples differ in it, the payload [kg] (:func:`query_of`). The outputs are the DMP's anchor g (d,)
and weights w (N_dmp, d) and the TP's weights w (N, n), flattened into one vector.

**How the weights are made comparable.** A weight is the amplitude of one kernel at one phase, so
weights of two CMPs mean the same thing only if the CMPs share the kernels (the same N and width,
for the DMP and for the TP), the phase (the same period 2 pi / Omega: phase phi is the same
fraction of the movement), and the start (y0, z0 of the DMP: the same start posture, so joint
torques at a phase belong to the same configurations); and the same robot, gains and learning
law. :class:`Generaliser` refuses samples that differ in any of these (ParameterError saying
which); the CMP database selects compatible rows (``app.store.cmp_database``). With those equal,
the DMP of a reach-and-return is affine in its target (Eq. 4 and the regression are linear in the
demonstration), which the models' linear part reproduces exactly, and the TP varies smoothly with it.

**The model's torques as the prior mean** (:class:`ModelPrior`, the default wherever a robot is at
hand). What the statistics regress is the TP minus the robot's rigid-body model of it: inverse
dynamics of the CMP's desired motion along the joint path it follows, as TP weights. The GP's prior
mean is then the model and the data correct it, as Nguyen-Tuong & Peters do for inverse dynamics
[NguyenTuong2010]_: a model is right about how torques change with the target (the reach's length
and direction change the accelerations and the postures they act in), which eight CMPs on one circle
cannot say away from it, and the learned TPs know what the model misses (the payload, a changed
inertia, the controller's own share). The same learner already uses this model's inertia to scale
its learning error (:mod:`cmp.torque_primitive`, 1).

**The learning state of a predicted CMP** (:meth:`Prediction.primitive`). The TP's covariances P
are those of the nearest stored CMP: Eq. (6) makes P a function of the phase and of how many
updates a TP has had, not of its data, so this treats the prediction as a TP learned as long as
its neighbours (a TP reset to P0 would weight its first update like a fresh one's). The learning
gain and lead start at the TP's initial values: a stored CMP's adapted gain describes its
converged state (the secant rule drives it to its lower bound at the noise floor, 0.2 for most of
the paper's targets), while the error at a new target is a jump, after which
:func:`cmp.torque_primitive.secant_gain` restarts at the initial gain too. No last error: no
execution at this target has been seen.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from cmp.errors import ParameterError
from cmp.ideal_torques import ideal_path_torques
from cmp.identification import RIDGE, identify, torques
from cmp.joint_path import JointPath
from cmp.learning import CMPParams, CompliantMovementPrimitive
from cmp.periodic_dmp import PeriodicDMP
from cmp.robot import Robot
from cmp.task_regression import MIN_ROWS, Regressor, RegressorParams, fit_regressor

TorquePrior = Callable[[PeriodicDMP], np.ndarray]
"""TP weights (N, n) [N m] that a model gives the CMP of a DMP: the prior mean of the TP."""


class ModelPrior:
    """The robot's rigid-body model as the TP's prior (module docstring): for a DMP, the inverse
    dynamics of its desired motion (RNEA along the joint path the CMP follows from q0, less the
    gravity compensation where the controller adds it; :func:`cmp.ideal_torques.ideal_path_torques`)
    fitted to the TP's kernels (:meth:`CompliantMovementPrimitive.tp_weights_for`). A law without a
    joint path (the paper's) takes the one the default posture resolves.

    ``parameters``: the model's inertial parameters (:mod:`cmp.identification`); None: the robot's
    own. :meth:`fit` identifies them from stored CMPs' TPs, which :class:`Generaliser` does.
    """

    def __init__(
        self,
        robot: Robot,
        q0: np.ndarray,
        params: CMPParams | None = None,
        parameters: np.ndarray | None = None,
        ridge: float = RIDGE,
    ):
        self.robot, self.q0 = robot, np.asarray(q0, float)
        params = params or CMPParams()
        self.params = params if params.posture is not None else CMPParams(sim=params.sim, tp=params.tp)
        self.parameters = None if parameters is None else np.asarray(parameters, float)
        self.ridge = ridge
        self._paths: dict[bytes, tuple[CompliantMovementPrimitive, JointPath]] = {}  # a path costs ~0.05 s

    def _path(self, dmp: PeriodicDMP) -> tuple[CompliantMovementPrimitive, JointPath]:
        key = b"".join(np.ascontiguousarray(a, float).tobytes() for a in (dmp.g, dmp.w, dmp.y0, dmp.z0, [dmp.omega]))
        if key not in self._paths:
            c = CompliantMovementPrimitive(dmp, self.robot.n, self.params)
            path = c.joint_path(self.robot, self.q0)
            assert path is not None  # self.params has a posture
            self._paths[key] = c, path
        return self._paths[key]

    def __call__(self, dmp: PeriodicDMP) -> np.ndarray:
        c, path = self._path(dmp)
        if self.parameters is None:
            return c.tp_weights_for(ideal_path_torques(self.robot, path))
        tau = torques(self.robot, self.parameters, path.q, path.v, path.a)
        return c.tp_weights_for(tau - np.array([self.robot.gravity_torques(q) for q in path.q]))

    def fit(self, samples: Sequence[StoredCMP]) -> ModelPrior:
        """This prior with the inertial parameters identified from the samples' TPs: a learned TP
        is the torque its motion needs less the gravity compensation, so tau_f + g(q_d) along each
        stored CMP's joint path is the measured torque of :func:`cmp.identification.identify`."""
        motions, measured = [], []
        for s in samples:
            c, path = self._path(s.dmp)
            gravity = np.array([self.robot.gravity_torques(q) for q in path.q])
            motions.append((path.q, path.v, path.a))
            measured.append(c.weights_feedforward(np.asarray(s.tp_w, float)) + gravity)
        fitted = ModelPrior(self.robot, self.q0, self.params, identify(self.robot, motions, measured, self.ridge))
        fitted._paths = self._paths  # the same paths
        return fitted


def query_of(target: np.ndarray | Sequence[float], payload_kg: float | None = None) -> np.ndarray:
    """The query vector of a task: its target [m] (d,), then its payload [kg] if given, (p,)."""
    t = np.asarray(target, float).ravel()
    return t if payload_kg is None else np.r_[t, float(payload_kg)]


@dataclass(frozen=True, eq=False)
class StoredCMP:
    """One learned CMP as the statistics see it: its query (p,), DMP, TP weights w (N, n) [N m]
    and covariances P (N,) (None when not kept)."""

    query: np.ndarray
    dmp: PeriodicDMP
    tp_w: np.ndarray
    tp_P: np.ndarray | None = None

    def outputs(self, prior: TorquePrior | None = None) -> np.ndarray:
        """What the statistics regress: the DMP's anchor and weights, and the TP's weights less the
        prior's for this DMP (none: the TP's own)."""
        tp = np.asarray(self.tp_w, float) - (0.0 if prior is None else prior(self.dmp))
        return np.concatenate([self.dmp.g, self.dmp.w.ravel(), tp.ravel()])


@dataclass(frozen=True, eq=False)
class Prediction:
    """A generalised CMP: its DMP and TP weights with their predictive standard deviations (same
    shapes), how far the query was from the stored CMPs (``distance``, in the queries' spread, see
    :meth:`cmp.task_regression.Regressor.distance`) and which stored CMP is nearest (its index)."""

    query: np.ndarray
    dmp: PeriodicDMP
    dmp_g_std: np.ndarray  # [m] (d,)
    dmp_w_std: np.ndarray  # (N_dmp, d)
    tp_w: np.ndarray  # [N m] (N, n)
    tp_w_std: np.ndarray  # [N m] (N, n)
    tp_P: np.ndarray | None  # the nearest stored CMP's covariances (N,), the predicted CMP's P
    distance: float
    nearest: int
    method: str

    def torque_band(self, basis_activations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """tau_f of Eq. (9) and its standard deviation [N m], both (K, n), for normalised kernel
        activations (K, N) along the period (the weights' errors taken as independent)."""
        return basis_activations @ self.tp_w, np.sqrt((basis_activations**2) @ (self.tp_w_std**2))

    def primitive(self, n_joints: int, params: CMPParams | None = None) -> CompliantMovementPrimitive:
        """The predicted CMP, ready to execute and learn: predicted DMP and TP, the learning state of
        the module docstring (nearest's P, initial gain and lead, no last error)."""
        c = CompliantMovementPrimitive(self.dmp, n_joints, params)
        if self.tp_w.shape != c.tp.w.shape:
            raise ParameterError(f"the predicted TP has shape {self.tp_w.shape}, this CMP's is {c.tp.w.shape}")
        c.tp.set_state(self.tp_w, self.tp_P if self.tp_P is not None else c.tp.P)
        return c


def _check_compatible(samples: Sequence[StoredCMP]) -> None:
    """Every sample shares the kernels, period, start and shapes (module docstring)."""
    a = samples[0]
    for i, s in enumerate(samples[1:], 1):
        why = []
        if s.query.shape != a.query.shape:
            why.append(f"query shape {s.query.shape} vs {a.query.shape}")
        if not np.isclose(s.dmp.omega, a.dmp.omega, rtol=1e-9):
            why.append(f"period {s.dmp.period:g} s vs {a.dmp.period:g} s")
        if s.dmp.params != a.dmp.params:
            why.append("DMP kernels or parameters")
        if s.dmp.y0.shape != a.dmp.y0.shape or not (
            np.allclose(s.dmp.y0, a.dmp.y0, atol=1e-9) and np.allclose(s.dmp.z0, a.dmp.z0, atol=1e-9)
        ):
            why.append(f"start {s.dmp.y0.tolist()} vs {a.dmp.y0.tolist()}")
        if np.shape(s.tp_w) != np.shape(a.tp_w):
            why.append(f"TP shape {np.shape(s.tp_w)} vs {np.shape(a.tp_w)}")
        if why:
            raise ParameterError(f"stored CMP {i} is not comparable with stored CMP 0: {', '.join(why)} differ")


class Generaliser:
    """A model fitted to stored CMPs of one task (same kernels, period, start, robot); predicts the CMP
    of a new query. ``params.method``: "gp" (the default) or "lwr" (:mod:`cmp.task_regression`).

    ``prior``: the TP's prior mean (module docstring); a :class:`ModelPrior` without parameters is
    identified from the samples first (:meth:`ModelPrior.fit`), any other is used as it is; None:
    the TPs alone.

    Raises ParameterError for fewer than :data:`~cmp.task_regression.MIN_ROWS` samples (none: no
    CMP to generalise from; one or two: too few to learn how the CMP varies, use the nearest one)
    and for samples that are not comparable.
    """

    def __init__(
        self, samples: Sequence[StoredCMP], params: RegressorParams | None = None, prior: TorquePrior | None = None
    ):
        samples = list(samples)
        if not samples:
            raise ParameterError("the database holds no CMP of this task to generalise from")
        if len(samples) < MIN_ROWS:
            raise ParameterError(
                f"generalisation needs at least {MIN_ROWS} stored CMPs of this task, the database has "
                f"{len(samples)}: too few to learn how the CMP varies (use the nearest stored CMP)"
            )
        _check_compatible(samples)
        self.samples = samples
        self.X = np.array([s.query for s in samples], float)
        if isinstance(prior, ModelPrior) and prior.parameters is None:  # given parameters: as they are
            prior = prior.fit(samples)
        self.prior = prior
        self.model: Regressor = fit_regressor(self.X, np.array([s.outputs(prior) for s in samples]), params)
        self.method = self.model.params.method + ("" if prior is None else "+model")

    def nearest(self, query: np.ndarray | Sequence[float]) -> int:
        """Index of the stored CMP whose query is nearest (Euclidean, in the queries' units)."""
        q = np.asarray(query, float)
        if q.shape != self.X.shape[1:] or not np.all(np.isfinite(q)):
            raise ParameterError(f"a query must be {self.X.shape[1]} finite numbers, got {q.tolist()}")
        return int(np.argmin(np.linalg.norm(self.X - q, axis=1)))

    def predict(self, query: np.ndarray | Sequence[float], extrapolate: bool = False) -> Prediction:
        """The CMP at ``query`` (p,). ParameterError for a query that is not finite, and for one
        farther than ``max_distance`` x the stored queries' spread from every stored CMP unless ``extrapolate``."""
        q = np.asarray(query, float)
        j = self.nearest(q)
        mean, std = self.model.predict(q[None], extrapolate)
        a = self.samples[j]
        d, n_dmp = a.dmp.g.shape[0], a.dmp.w.size
        g, w, tw = mean[0, :d], mean[0, d : d + n_dmp], mean[0, d + n_dmp :]
        dmp = PeriodicDMP(a.dmp.omega, g, w.reshape(a.dmp.w.shape), a.dmp.y0, a.dmp.z0, a.dmp.params)
        if self.prior is not None:
            tw = tw + self.prior(dmp).ravel()  # the model's TP for the predicted motion, and the data's correction
        return Prediction(
            q,
            dmp,
            std[0, :d],
            std[0, d : d + n_dmp].reshape(a.dmp.w.shape),
            tw.reshape(np.shape(a.tp_w)),
            std[0, d + n_dmp :].reshape(np.shape(a.tp_w)),
            None if a.tp_P is None else np.array(a.tp_P, float),
            float(self.model.distance(q[None])[0]),
            j,
            self.method,
        )


__all__ = ["Generaliser", "ModelPrior", "Prediction", "StoredCMP", "TorquePrior", "query_of"]
