"""Statistical generalisation (cmp.generalisation, cmp.task_regression): exact DMPs, uncertainty that
grows outside the database, refusals of bad, far and too-small inputs, and a 3-D robot."""

from __future__ import annotations

import numpy as np
import pytest

from cmp.errors import ParameterError
from cmp.experiments import ReachingScenario
from cmp.generalisation import Generaliser, StoredCMP, query_of
from cmp.robots import available
from cmp.task_regression import LOG_BOUNDS, GaussianProcess, RegressorParams

needs_robots = pytest.mark.skipif(not available("panda"), reason="example-robot-data is not installed")
SC = ReachingScenario(n_targets=8)
METHODS = ("gp", "lwr")


def smooth_tp(target: np.ndarray, y0, n_kernels: int = 50, n: int = 3) -> np.ndarray:
    """A TP that varies smoothly and nonlinearly with the target, (N, n) [N m]."""
    u = np.asarray(target, float) - np.asarray(y0, float)
    phase = np.linspace(0, 2 * np.pi, n_kernels, endpoint=False)[:, None]
    k = np.arange(1, n + 1)[None]
    return (u[0] + 0.5 * u[1] ** 2) * np.sin(k * phase) + (u[1] + 0.3 * u[0] * u[1]) * np.cos(k * phase)


def samples(scenario: ReachingScenario, n_joints: int = 3) -> list[StoredCMP]:
    return [
        StoredCMP(query_of(t), scenario.primitive(t, n_joints).dmp, smooth_tp(t, scenario.y0, n=n_joints))
        for t in scenario.targets()
    ]


@pytest.fixture(scope="module")
def database():
    return samples(SC)


@pytest.fixture(scope="module", params=METHODS)
def model(request, database):
    return Generaliser(database, RegressorParams(method=request.param))


def test_the_predicted_dmp_is_the_one_the_target_s_demonstration_gives(model):
    """The DMP is affine in its target: its prediction at a new target is that target's own DMP."""
    target = np.array([1.6, 1.9])
    pred = model.predict(target)
    own = SC.primitive(target, 3).dmp
    np.testing.assert_allclose(pred.dmp.w, own.w, atol=1e-7)
    np.testing.assert_allclose(pred.dmp.g, own.g, atol=1e-9)
    assert np.all(pred.dmp_w_std == 0.0)


def test_the_prediction_beats_the_nearest_stored_tp(model, database):
    """Between stored targets, the predicted TP is closer to the true one than the nearest stored TP."""
    held = ReachingScenario(angle_offset_deg=22.5).targets()
    truth = np.array([smooth_tp(t, SC.y0) for t in held])
    pred = np.array([model.predict(t).tp_w for t in held])
    nearest = np.array([database[model.nearest(t)].tp_w for t in held])
    assert np.sqrt(np.mean((pred - truth) ** 2)) < 0.5 * np.sqrt(np.mean((nearest - truth) ** 2))


def test_the_uncertainty_is_larger_outside_the_database_s_hull_than_inside(model):
    """The TP's predictive std beyond the circle of stored targets exceeds the std inside it, and
    grows with the distance."""
    angles = np.radians(22.5 + 45.0 * np.arange(8))[:, None]
    circle = np.hstack([np.cos(angles), np.sin(angles)])
    inside, outside, farther = (np.array(SC.y0) + r * circle for r in (0.6, 1.3, 1.6))
    std = {
        name: np.mean([model.predict(t, extrapolate=True).tp_w_std.mean() for t in ts])
        for name, ts in (("in", inside), ("out", outside), ("far", farther))
    }
    assert std["in"] < std["out"] < std["far"]


def test_a_query_far_outside_the_database_is_refused_with_the_reason(model):
    """A target farther than max_distance x the stored targets' spread from all of them is refused."""
    far = np.array([3.5, 1.5])  # 1.5 m beyond the circle; the stored targets' spread is 0.71 m
    with pytest.raises(ParameterError, match="too far outside the database"):
        model.predict(far)
    assert model.predict(far, extrapolate=True).distance > 1.0


@pytest.mark.parametrize("bad", [[np.nan, 1.0], [1.0, np.inf], [1.0]])
def test_a_query_that_is_not_finite_or_of_the_wrong_size_is_refused(model, bad):
    """NaN, inf and a wrong length are ParameterErrors."""
    with pytest.raises(ParameterError):
        model.predict(bad)


@pytest.mark.parametrize("n", [0, 1, 2])
def test_a_database_too_small_to_generalise_from_says_so(database, n):
    """0, 1 and 2 stored CMPs: a ParameterError that says how many there are and why that is too few."""
    with pytest.raises(ParameterError, match="no CMP" if n == 0 else f"database has {n}"):
        Generaliser(database[:n])


def test_three_stored_cmps_are_enough_for_a_prediction(database):
    """The smallest database fits (constant mean) and predicts with a finite std."""
    pred = Generaliser(database[:3]).predict(SC.targets()[1] * 0.98 + 0.02 * np.array(SC.y0))
    assert np.all(np.isfinite(pred.tp_w_std)) and pred.tp_w_std.max() > 0


def test_samples_of_another_period_or_start_are_not_mixed(database):
    """A stored CMP of another period or start is refused, naming what differs."""
    other = ReachingScenario(period=3.0)
    t = other.targets()[0]
    odd = StoredCMP(query_of(t), other.primitive(t, 3).dmp, smooth_tp(t, SC.y0))
    with pytest.raises(ParameterError, match="period"):
        Generaliser([*database, odd])
    moved = ReachingScenario(y0=(1.0, 1.4))
    odd = StoredCMP(query_of(t), moved.primitive(t, 3).dmp, smooth_tp(t, SC.y0))
    with pytest.raises(ParameterError, match="start"):
        Generaliser([*database, odd])


def test_a_query_input_every_sample_shares_cannot_be_varied(database):
    """With every stored payload 0 kg, a query at 2 kg is refused; at 0 kg it predicts."""
    with_payload = [StoredCMP(query_of(s.query, 0.0), s.dmp, s.tp_w) for s in database]
    g = Generaliser(with_payload)
    g.predict(query_of(SC.targets()[0], 0.0))
    with pytest.raises(ParameterError, match="same value"):
        g.predict(query_of(SC.targets()[0], 2.0))


def test_the_fit_is_deterministic_and_maximises_the_marginal_likelihood(database):
    """Two fits give the same hyper-parameters, and moving them within their bounds lowers the
    marginal likelihood."""
    X = np.array([s.query for s in database])
    Y = np.array([s.outputs() for s in database])
    a, b = GaussianProcess(X, Y), GaussianProcess(X, Y)
    np.testing.assert_array_equal(a.theta, b.theta)
    for k in range(len(a.theta)):
        for step in (-0.3, 0.3):
            theta = a.theta.copy()
            theta[k] += step
            key = "ell" if k < len(theta) - 2 else ("sf" if k == len(theta) - 2 else "sn")
            lo, hi = LOG_BOUNDS[key]
            if lo <= theta[k] <= hi:
                assert a._nll(theta) > a.nll - 1e-9


def test_the_predicted_cmp_starts_from_the_nearest_stored_covariances(database):
    """Prediction.primitive: predicted DMP and TP, the nearest stored CMP's P, the initial gain."""
    P = np.linspace(0.5, 0.9, 50)
    stored = [StoredCMP(s.query, s.dmp, s.tp_w, P) for s in database]
    pred = Generaliser(stored).predict(np.array([1.6, 1.9]))
    c = pred.primitive(3, SC.cmp)
    np.testing.assert_array_equal(c.tp.P, P)
    np.testing.assert_allclose(c.feedforward(), pred.torque_band(c._psi_norm)[0])
    assert c.learning_gain == SC.cmp.tp.initial_gain and c.learning_state().last_error is None


@needs_robots
def test_the_panda_s_cmps_generalise_in_three_dimensions():
    """On the Panda (3-D targets, 7 joints) a fit to 6 targets predicts a 3-D DMP that reaches the
    new target and a TP of 7 joints, and its predicted CMP executes."""
    panda = ReachingScenario.on("panda", n_targets=6)
    data = samples(panda, n_joints=7)
    g = Generaliser(data)
    held = ReachingScenario.on("panda", n_targets=6, angle_offset_deg=30.0).targets()[0]
    pred = g.predict(held)
    assert pred.tp_w.shape == (50, 7) and pred.dmp.y0.shape == (3,)
    np.testing.assert_allclose(pred.dmp.w, panda.primitive(held, 7).dmp.w, atol=1e-7)
    arm = panda.make_robot()
    ex = pred.primitive(arm.n, panda.cmp).execute(arm, panda.initial_configuration(arm))
    assert ex.diverged is None and np.isfinite(ex.rms_error)


# --- the robot's model as the prior mean --------------------------------------------------------


@pytest.fixture(scope="module")
def learned():
    """The paper's 8 targets learned for 15 iterations, and the arm, start and law they share."""
    from cmp.experiments import run_reaching

    sc = ReachingScenario()
    r = run_reaching(sc, 15, None)
    arm = sc.make_robot()
    stored = [
        StoredCMP(query_of(t), sc.primitive(t, arm.n).dmp, w, P)
        for t, w, P in zip(r.targets, r.tp_weights_pre_bump, r.tp_P_pre_bump)
    ]
    return sc, arm, sc.initial_configuration(arm), stored


def test_the_model_prior_is_the_inverse_dynamics_of_the_desired_motion_as_a_tp(learned):
    """ModelPrior's TP for a DMP reproduces RNEA along the CMP's joint path through the TP's kernels."""
    from cmp.generalisation import ModelPrior
    from cmp.ideal_torques import ideal_path_torques, relative_rms

    sc, arm, q0, _ = learned
    c = sc.primitive(np.array([1.5, 2.2]), arm.n)
    c.tp.set_state(ModelPrior(arm, q0, sc.cmp)(c.dmp), c.tp.P)
    assert relative_rms(c.feedforward(), ideal_path_torques(arm, c.joint_path(arm, q0))) < 0.01


def test_about_the_model_the_first_try_between_and_inside_the_stored_targets_beats_the_tps_alone(learned):
    """Held-out targets between the stored ones and on a smaller circle: the GP about the robot's
    model (which says how torques change with the reach) tracks better on the first try than the GP
    of the TPs alone and than the model alone; the data correct what the model misses."""
    from cmp.generalisation import ModelPrior
    from cmp.learning import iterate_batch

    sc, arm, q0, stored = learned
    prior = ModelPrior(arm, q0, sc.cmp)
    about_model, alone = Generaliser(stored, prior=prior), Generaliser(stored)
    assert about_model.method == "gp+model" and alone.method == "gp"
    held = np.vstack([ReachingScenario(angle_offset_deg=22.5).targets(), ReachingScenario(radius=0.7).targets()])

    def first_try(cmps) -> float:
        return float(np.mean([ex.rms_error for ex in iterate_batch(cmps, arm, q0)]))

    with_model = first_try([about_model.predict(t).primitive(arm.n, sc.cmp) for t in held])
    without = first_try([alone.predict(t).primitive(arm.n, sc.cmp) for t in held])
    model_only = []
    for t in held:
        c = sc.primitive(t, arm.n)
        c.tp.set_state(prior(c.dmp), c.tp.P)
        model_only.append(c)
    assert with_model < 0.5 * without and with_model < 0.5 * first_try(model_only)


def test_about_a_model_identified_from_the_tps_an_arm_unlike_its_model_generalises():
    """Links twice as heavy as the model the learner and the prior have: the database's TPs tell
    the prior how heavy (its parameters identified from them), and the first try between and inside
    the stored targets beats the GP about the model as it is."""
    from cmp.generalisation import ModelPrior
    from cmp.learning import iterate_batch

    sc = ReachingScenario()
    nominal = sc.make_robot()
    plant = nominal.with_params(mass_scale=2.0)
    q0 = sc.initial_configuration(nominal)
    stored = [sc.primitive(t, nominal.n) for t in sc.targets()]
    for c in stored:
        c.joint_path(nominal, q0)  # the learner's model is the nominal arm
    for _ in range(15):
        iterate_batch(stored, plant, q0)
    samples = [StoredCMP(query_of(t), c.dmp, c.tp.w.copy(), c.tp.P.copy()) for t, c in zip(sc.targets(), stored)]
    prior = ModelPrior(nominal, q0, sc.cmp)
    identified, as_is = Generaliser(samples, prior=prior), Generaliser(samples, prior=prior.__call__)
    assert identified.prior is not prior and identified.prior.parameters is not None
    held = ReachingScenario(radius=0.7).targets()

    def first_try(g: Generaliser) -> float:
        cmps = [g.predict(t).primitive(nominal.n, sc.cmp) for t in held]
        for c in cmps:
            c.joint_path(nominal, q0)
        return float(np.mean([ex.rms_error for ex in iterate_batch(cmps, plant, q0)]))

    assert first_try(identified) < 0.25 * first_try(as_is)
