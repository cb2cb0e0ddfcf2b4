"""The CMP (Eq. 1) and its learning by repetition: execute under Eq. (8), learn the TP from Eq. (10)."""

import numpy as np
import pytest

from cmp.controller import Gains
from cmp.errors import ParameterError
from cmp.ideal_torques import ideal_torques, relative_rms
from cmp.learning import CMPParams, CompliantMovementPrimitive, LearningState
from cmp.periodic_dmp import PeriodicDMP
from cmp.simulation import SimParams
from cmp.torque_primitive import TPParams
from cmp.trajectory import reach_and_return

SEED = np.array([2.4, -1.7, -0.5])
Y0, GOAL = np.array([1.0, 1.5]), np.array([2.0, 1.5])


@pytest.fixture(scope="module")
def dmp():
    return PeriodicDMP.fit(reach_and_return(Y0, GOAL, 2.0, 0.01))


@pytest.fixture(scope="module")
def learned(arm, q0, dmp):
    """A CMP after 15 learning iterations on one target, with the RMS error of every iteration."""
    cmp_ = CompliantMovementPrimitive(dmp, arm.n)
    errors = [cmp_.iterate(arm, q0).rms_error for _ in range(15)]
    return cmp_, errors


def test_reference_is_one_period_of_the_dmp_at_the_control_step(dmp):
    """The precomputed reference is the DMP rollout over one period at sim.dt, with phase Omega t."""
    cmp_ = CompliantMovementPrimitive(dmp, 3)
    K = int(round(dmp.period / 0.01))
    assert cmp_.reference.n_samples == K
    np.testing.assert_allclose(cmp_.reference.y, dmp.rollout(0.01, K).y)
    np.testing.assert_allclose(cmp_.phi, dmp.omega * 0.01 * np.arange(K))


def test_feedforward_equals_the_torque_primitive_along_the_phase(dmp):
    """feedforward() = tp.torque(phi) at every control step (Eq. 9)."""
    cmp_ = CompliantMovementPrimitive(dmp, 3)
    rng = np.random.default_rng(5)
    cmp_.tp.set_state(rng.normal(size=cmp_.tp.w.shape), np.ones(cmp_.tp.P.shape))
    np.testing.assert_allclose(cmp_.feedforward(), cmp_.tp.torque(cmp_.phi), rtol=1e-12, atol=1e-12)


def test_learn_feeds_the_recorded_errors_to_the_torque_primitive(arm, q0, dmp):
    """learn(execution) equals tp.learn(phi, e_learn, Omega, initial gain), the lagged update of Eqs. (5)-(6)."""
    a, b = CompliantMovementPrimitive(dmp, arm.n), CompliantMovementPrimitive(dmp, arm.n)
    ex = a.execute(arm, q0)
    a.learn(ex)
    b.tp.learn(b.phi, ex.e_learn, dmp.omega, a.tp.params.initial_gain)
    np.testing.assert_allclose(a.tp.w, b.tp.w, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(a.tp.P, b.tp.P, rtol=1e-12)


def test_execute_without_tp_uses_pure_feedback(arm, q0, learned):
    """use_tp=False executes with zero feed-forward even when the TP has been learned."""
    cmp_, _ = learned
    assert np.abs(cmp_.feedforward()).max() > 0.1
    ex = cmp_.execute(arm, q0, use_tp=False)
    np.testing.assert_array_equal(ex.tau_f, 0.0)


def test_learning_reduces_the_tracking_error(learned):
    """Repeating the movement cuts the RMS error below 1 mm (from 0.29 m) within 5 iterations, falling
    at every one of them, and it stays there, within 1.5x of its best, to iteration 15 (Fig. 3 left)."""
    _, errors = learned
    assert all(b < a for a, b in zip(errors[:5], errors[1:5]))
    assert errors[4] < 1e-3 < errors[0] / 100
    assert max(errors[5:]) < 1.5 * min(errors)


def test_learned_tp_approaches_the_inverse_dynamics(arm, q0, learned):
    """After 15 iterations the TP is within 30 % RMS of the RNEA torques of the executed motion (Fig. 2)."""
    cmp_, _ = learned
    ex = cmp_.execute(arm, q0)
    assert relative_rms(ex.tau_f, ideal_torques(arm, ex)) < 0.3
    first = CompliantMovementPrimitive(cmp_.dmp, arm.n).execute(arm, q0)
    assert relative_rms(first.tau_f, ideal_torques(arm, first)) == pytest.approx(1.0)  # zero TP at the start


def test_iterate_skips_learning_on_a_diverged_execution(arm, q0, dmp):
    """A diverged execution is returned but not learned from: the TP stays untouched."""
    params = CMPParams(gains=Gains(kp=1e7), sim=SimParams(dt=0.01, substeps=1))
    cmp_ = CompliantMovementPrimitive(dmp, arm.n, params)
    w, P = cmp_.tp.w.copy(), cmp_.tp.P.copy()
    ex = cmp_.iterate(arm, q0)
    assert ex.diverged is not None
    np.testing.assert_array_equal(cmp_.tp.w, w)
    np.testing.assert_array_equal(cmp_.tp.P, P)


def test_retreat_makes_the_last_update_again_at_half_its_gain(arm, q0, dmp):
    """retreat() puts the weights back to before the last update and makes it again at half the
    gain: the same weights as a twin that made that update at half the gain; again, at half that
    gain, then never below the gain bounds. Before any update there is nothing to undo."""
    cmp_ = CompliantMovementPrimitive(dmp, arm.n)
    assert not cmp_.retreat()
    ex = cmp_.execute(arm, q0)
    cmp_.learn(ex)
    gain, floor = cmp_.tp.params.initial_gain, cmp_.tp.params.gain_bounds[0]
    assert gain / 4 < floor < gain / 2  # the defaults: 0.5, then 0.25, then the floor 0.2
    for expected in (gain / 2, floor, floor):
        assert cmp_.retreat()
        twin = CompliantMovementPrimitive(dmp, arm.n)
        twin.learning_gain = expected
        twin.learn(ex)
        np.testing.assert_allclose(cmp_.tp.w, twin.tp.w, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(cmp_.tp.P, twin.tp.P, rtol=1e-12)
        assert cmp_.learning_gain == expected


def test_heavy_links_under_gravity_learn_by_backing_off_a_diverging_update():
    """2 kg links under gravity sag 0.8 m before anything is learned; the first updates overshoot
    and an execution diverges. Learning goes on by retreating (without it, one target executed the
    same diverging weights for 20 iterations and the mean stalled at 36 mm): at iteration 25 the
    mean is below 1 mm and the worst target below 3 mm, with at most two divergences."""
    from cmp.arm import ArmParams
    from cmp.experiments import ReachingScenario, run_reaching

    r = run_reaching(ReachingScenario(arm=ArmParams(link_mass=2.0, gravity=True)), 25, None)
    assert r.mean_rms[-1] < 1e-3 and np.nanmax(r.rms_error[-1]) < 3e-3
    assert sum(d is not None for row in r.diverged for d in row) <= 2


def test_iterate_learns_from_a_normal_execution(arm, q0, dmp):
    """A successful execution changes the TP weights."""
    cmp_ = CompliantMovementPrimitive(dmp, arm.n)
    ex = cmp_.iterate(arm, q0)
    assert ex.diverged is None
    assert np.abs(cmp_.tp.w).max() > 0.0


def test_ideal_torques_are_rnea_of_the_recorded_motion(arm, q0, dmp):
    """ideal_torques(arm, ex)[k] = RNEA(q_k, q'_k, q''_k), shape (K, n)."""
    ex = CompliantMovementPrimitive(dmp, arm.n).execute(arm, q0)
    tau = ideal_torques(arm, ex)
    assert tau.shape == ex.q.shape
    for k in (0, 50, 150):
        np.testing.assert_allclose(tau[k], arm.inverse_dynamics(ex.q[k], ex.v[k], ex.a[k]), rtol=1e-12)


def test_relative_rms_known_answers():
    """relative_rms(b, b) = 0, relative_rms(0, b) = 1, relative_rms(2 b, b) = 1, relative_rms(1.1 b, b) = 0.1."""
    b = np.array([[1.0, -2.0], [3.0, 0.5]])
    assert relative_rms(b, b) == 0.0
    assert relative_rms(np.zeros_like(b), b) == pytest.approx(1.0)
    assert relative_rms(2 * b, b) == pytest.approx(1.0)
    assert relative_rms(1.1 * b, b) == pytest.approx(0.1)
    assert np.isfinite(relative_rms(b, np.zeros_like(b)))


def test_a_shared_tp_instance_is_used_as_given(dmp):
    """A CMP built with an existing TorquePrimitive uses that very object."""
    first = CompliantMovementPrimitive(dmp, 3)
    second = CompliantMovementPrimitive(dmp, 3, tp=first.tp)
    assert second.tp is first.tp


def test_learning_state_round_trips_as_a_frozen_copy(arm, q0, dmp):
    """learning_state() after some learning restores into another CMP as the same gain and errors,
    and later learning of the original does not change the copy taken before."""
    a = CompliantMovementPrimitive(dmp, arm.n)
    for _ in range(3):
        a.iterate(arm, q0)
    state = a.learning_state()
    assert state.gain == a.learning_gain != 1.0
    assert state.last_error is not None and state.last_error.shape == (len(a.phi), arm.n)
    assert not state.last_error.flags.writeable
    b = CompliantMovementPrimitive(dmp, arm.n)
    assert b.learning_state().gain == b.tp.params.initial_gain and b.learning_state().last_error is None
    b.restore_learning_state(state)
    again = b.learning_state()
    assert again.gain == state.gain
    np.testing.assert_array_equal(again.last_error, state.last_error)
    before = state.last_error.copy()
    a.iterate(arm, q0)
    np.testing.assert_array_equal(state.last_error, before)


def test_restored_learning_state_makes_the_next_update_that_of_an_uninterrupted_run(arm, q0, dmp):
    """A fresh CMP given the TP weights and the learning state of one that learned 4 times makes
    the same secant-gain update as the original's 5th iteration, bit for bit; with the weights
    alone (the gain restarts at 1) it does not."""
    original = CompliantMovementPrimitive(dmp, arm.n)
    for _ in range(4):
        original.iterate(arm, q0)
    resumed = CompliantMovementPrimitive(dmp, arm.n)
    resumed.tp.set_state(original.tp.w, original.tp.P)
    resumed.restore_learning_state(original.learning_state())
    weights_only = CompliantMovementPrimitive(dmp, arm.n)
    weights_only.tp.set_state(original.tp.w, original.tp.P)
    for c in (original, resumed, weights_only):
        c.iterate(arm, q0)
    assert resumed.learning_gain == original.learning_gain
    np.testing.assert_array_equal(resumed.tp.w, original.tp.w)
    np.testing.assert_array_equal(resumed.tp.P, original.tp.P)
    assert weights_only.learning_gain != original.learning_gain
    assert not np.array_equal(weights_only.tp.w, original.tp.w)


@pytest.mark.parametrize(
    "state, match",
    [
        (LearningState(50.0), "outside the bounds"),
        (LearningState(1.0, np.zeros((7, 3))), "shape"),
    ],
)
def test_restoring_a_learning_state_that_does_not_fit_is_refused_and_changes_nothing(arm, q0, dmp, state, match):
    """A gain beyond gain_bounds or errors of another shape raise ParameterError; the CMP keeps its state."""
    c = CompliantMovementPrimitive(dmp, arm.n)
    c.iterate(arm, q0)
    c.iterate(arm, q0)
    before = c.learning_state()
    with pytest.raises(ParameterError, match=match):
        c.restore_learning_state(state)
    assert c.learning_gain == before.gain
    np.testing.assert_array_equal(c.learning_state().last_error, before.last_error)


@pytest.mark.parametrize("gain, error", [(float("nan"), None), (0.0, None), (1.0, [[float("inf"), 0.0]])])
def test_a_learning_state_must_be_finite(gain, error):
    """A non-finite or non-positive gain, or non-finite errors, cannot make a LearningState."""
    with pytest.raises(ParameterError):
        LearningState(gain, None if error is None else np.array(error))


def test_the_default_learning_error_is_the_torque_each_step_lacked(arm, q0, dmp):
    """e_learn = (tau - tau_f) + M(q_d) (mean acceleration error of the step), the literal form of
    cmp.reference_forms, with M the inertia of the arm the CMP's path was resolved on; after a change
    of the arm's inertia (the paper's x5) the learner keeps that model."""
    from cmp.reference_forms import inverse_learning_error

    c = CompliantMovementPrimitive(dmp, arm.n)
    assert c.tp.params.learning_error == "inverse"
    path = c.joint_path(arm, q0)
    np.testing.assert_allclose(path.inertia[7], arm.mass_matrix(path.q[7]), rtol=1e-12)
    heavy = arm.with_params(inertia_scale=5.0)
    assert c.joint_path(heavy, q0) is path  # same kinematics: the learner's model stays
    rng = np.random.default_rng(3)
    c.tp.set_state(rng.normal(scale=2.0, size=c.tp.w.shape), c.tp.P)
    for robot in (arm, heavy):
        ex = c.execute(robot, q0)
        K = len(ex.t)
        e = inverse_learning_error(
            ex.tau[:-1], ex.tau_f[:-1], path.inertia[:-1], path.v[:-1], path.v[1:], ex.v[:-1], ex.v[1:], 0.01
        )
        np.testing.assert_allclose(ex.e_learn[:-1], e, rtol=1e-9, atol=1e-9)
        assert K == len(c.phi) and np.abs(ex.e_learn).max() > 1.0


def test_the_eq10_learning_error_is_eq10(arm, q0, dmp):
    """learning_error="eq10": e_learn is Eq. (10)'s PD image of the task and joint-path errors."""
    from cmp.reference_forms import learning_error, null_space_projector, pseudo_inverse
    from cmp.torque_primitive import EQ10_LEAD

    p = CMPParams(tp=TPParams(learning_error="eq10", initial_gain=1.0, lead=EQ10_LEAD))
    c = CompliantMovementPrimitive(dmp, arm.n, p)
    ex = c.execute(arm, q0)
    path = c.joint_path(arm, q0)
    g = p.gains
    for k in range(0, len(ex.t), 23):
        J = arm.jacobian(ex.q[k])
        Jp = pseudo_inverse(J)
        dq, dv = path.q[k] - ex.q[k], path.v[k] - ex.v[k]
        e = learning_error(
            Jp,
            ex.y_d[k] - ex.y[k],
            ex.yd_d[k] - ex.yd[k],
            20.0,
            10.0,
            null_space_projector(J, Jp),
            dq * g.kq / g.kp,
            dv * g.kn / g.kd,
        )
        np.testing.assert_allclose(ex.e_learn[k], e, rtol=1e-9, atol=1e-9)


def test_a_feedback_only_baseline_takes_the_cmps_joint_path_with_the_inertia_of_its_own_arm(arm, q0, dmp):
    """feedback_only at the CMP's step and posture reuses the CMP's joint path (the same q_d, not resolved
    again) with M(q_d) of the arm it runs on; at another step it resolves its own."""
    from cmp.joint_path import resolve
    from cmp.wall_test import HIGH_GAIN_1KHZ

    cmp_ = CompliantMovementPrimitive(dmp, arm.n)
    path = cmp_.joint_path(arm, q0)
    heavy = arm.with_params(inertia_scale=5.0)
    shared = cmp_.feedback_only(Gains(kp=1000.0), cmp_.params.sim).joint_path(heavy, q0)
    assert shared.q is path.q and shared.v is path.v
    np.testing.assert_array_equal(shared.inertia, np.array([heavy.mass_matrix(q) for q in path.q]))
    assert not np.allclose(shared.inertia, path.inertia)
    fresh = resolve(heavy, q0, cmp_.reference, cmp_.params.posture)
    np.testing.assert_array_equal(shared.q, fresh.q)
    fine = cmp_.feedback_only(Gains(), HIGH_GAIN_1KHZ)
    assert fine.joint_path(arm, q0).q.shape == (fine.reference.n_samples, arm.n) != path.q.shape
