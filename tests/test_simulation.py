"""One execution: Eq. (8) at the control step, Pinocchio ABA at the physics step, optional wall."""

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from cmp.arm import ArmParams, PlanarArm
from cmp.contact import Wall, impulse
from cmp.controller import Gains
from cmp.errors import ParameterError
from cmp.execution import Execution
from cmp.joint_path import PostureParams, resolve
from cmp.reference_forms import learning_error, pseudo_inverse
from cmp.simulation import SimParams, execute
from cmp.trajectory import Trajectory, reach_and_return

SEED = np.array([2.4, -1.7, -0.5])
Y0, GOAL = np.array([1.0, 1.5]), np.array([2.0, 1.5])
LOW = Gains(kp=100.0, kd=20.0, ki=0.0, kn=2.0)  # low, compliant gains of the paper's kind
SIM = SimParams(dt=0.01, substeps=10)  # 0.01 s control step (Sec. 3), 1 ms physics
ARRAYS = ("t", "y_d", "y", "yd_d", "yd", "q", "v", "a", "tau", "tau_f", "e_learn", "force")


@pytest.fixture(scope="module")
def reach():
    return reach_and_return(Y0, GOAL, 2.0, 0.01)


@pytest.fixture(scope="module")
def feedback_only(arm, q0, reach):
    return execute(arm, q0, reach, np.zeros((reach.n_samples, 3)), LOW, SIM)


def _hold(y, K, dt=0.01):
    y = np.tile(y, (K, 1))
    return Trajectory(dt, y, np.zeros_like(y), np.zeros_like(y))


def _circle(q0_y, period=2.0, dt=0.01, radius=0.2):
    """A circle through q0_y, entered at full speed: y_d'(0) is not zero."""
    t = np.arange(0.0, period, dt)
    w = 2 * np.pi / period
    c = np.asarray(q0_y) - [radius, 0.0]
    y = c + radius * np.stack([np.cos(w * t), np.sin(w * t)], axis=1)
    yd = radius * w * np.stack([-np.sin(w * t), np.cos(w * t)], axis=1)
    return Trajectory(dt, y, yd, -(w**2) * (y - c))


def test_an_execution_starts_moving_with_its_reference(arm, q0, reach):
    """The identical initial condition of ILC: a reference entered at speed starts the arm at the
    joint path's velocity (J q'(0) = y_d'(0)), or at the least-squares one without a path; a
    rest-to-rest reach starts at rest."""
    circle = _circle(arm.forward_kinematics(q0))
    assert np.linalg.norm(circle.yd[0]) > 0.5
    path = resolve(arm, q0, circle, PostureParams())
    zero = np.zeros((circle.n_samples, 3))
    on_path = execute(arm, q0, circle, zero, LOW, SIM, joint_path=path)
    np.testing.assert_allclose(on_path.v[0], path.v[0], atol=1e-12)
    np.testing.assert_allclose(arm.jacobian(q0) @ on_path.v[0], circle.yd[0], atol=1e-9)
    plain = execute(arm, q0, circle, zero, LOW, SIM)
    np.testing.assert_allclose(arm.jacobian(q0) @ plain.v[0], circle.yd[0], atol=1e-9)
    assert np.allclose(np.linalg.pinv(arm.jacobian(q0)) @ circle.yd[0], plain.v[0])  # the least-norm one
    assert not np.any(execute(arm, q0, reach, np.zeros((reach.n_samples, 3)), LOW, SIM).v[0])
    np.testing.assert_allclose(on_path.yd[0], circle.yd[0], atol=1e-9)  # no velocity error at phase 0


def test_zero_gains_zero_tp_from_rest_stays_at_rest(arm, q0):
    """No gravity, no torque, no reference motion: the arm does not move at all."""
    ex = execute(arm, q0, _hold(arm.forward_kinematics(q0), 50), np.zeros((50, 3)), Gains(0.0, 0.0, 0.0, 0.0))
    assert ex.diverged is None
    np.testing.assert_array_equal(ex.v, 0.0)
    np.testing.assert_array_equal(ex.q, np.tile(q0, (50, 1)))
    np.testing.assert_array_equal(ex.tau, 0.0)


def test_holding_the_start_under_feedback_stays_at_rest(arm, q0):
    """With low feedback gains and a reference resting at the start, all errors vanish and nothing moves."""
    ex = execute(arm, q0, _hold(arm.forward_kinematics(q0), 50), np.zeros((50, 3)), LOW)
    np.testing.assert_allclose(ex.q, np.tile(q0, (50, 1)), atol=1e-12)
    np.testing.assert_allclose(ex.tau, 0.0, atol=1e-10)
    assert ex.rms_error < 1e-12


def test_exact_gravity_feedforward_holds_the_arm_still(q0):
    """With gravity, tau_f = RNEA(q0, 0, 0) and zero gains keep the arm at rest; without it, the arm falls."""
    heavy = PlanarArm(ArmParams(gravity=True))
    tau_g = heavy.inverse_dynamics(q0, np.zeros(3), np.zeros(3))
    ref = _hold(heavy.forward_kinematics(q0), 50)
    held = execute(heavy, q0, ref, np.tile(tau_g, (50, 1)), Gains(0.0, 0.0, 0.0, 0.0))
    np.testing.assert_allclose(held.q, np.tile(q0, (50, 1)), atol=1e-9)
    np.testing.assert_allclose(held.v, 0.0, atol=1e-9)
    dropped = execute(heavy, q0, ref, np.zeros((50, 3)), Gains(0.0, 0.0, 0.0, 0.0))
    assert np.abs(dropped.q[-1] - q0).max() > 0.1


def test_open_loop_replay_of_the_inverse_dynamics_reproduces_the_motion(arm, q0, reach):
    """substeps = 1: RNEA of the recorded (q, q', q'') equals the applied torque, and replaying it open loop
    (zero gains) reproduces the joint trajectory."""
    sim = SimParams(dt=0.01, substeps=1)
    K = reach.n_samples
    first = execute(arm, q0, reach, np.zeros((K, 3)), LOW, sim)
    assert first.diverged is None
    tau_id = np.array([arm.inverse_dynamics(q, v, a) for q, v, a in zip(first.q, first.v, first.a)])
    np.testing.assert_allclose(tau_id, first.tau, atol=1e-9)
    replay = execute(arm, q0, reach, tau_id, Gains(0.0, 0.0, 0.0, 0.0), sim)
    np.testing.assert_allclose(replay.q, first.q, atol=1e-7)


def test_inverse_dynamics_feedforward_of_the_desired_motion_makes_tracking_accurate(arm, q0, reach, feedback_only):
    """Low gains alone lag far behind; adding RNEA torques of the desired joint motion cuts the error over 5x."""
    qs, q = [], q0
    for y in reach.y:
        q = arm.inverse_kinematics(y, q)
        qs.append(q)
    joint = Trajectory.from_periodic_positions(reach.dt, np.array(qs))
    tau_id = np.array([arm.inverse_dynamics(*s) for s in zip(joint.y, joint.yd, joint.ydd)])
    with_ff = execute(arm, q0, reach, tau_id, LOW, SIM)
    assert feedback_only.rms_error > 0.1  # the paper's Fig. 1: without TP the low-gain loop cannot track
    assert with_ff.rms_error < feedback_only.rms_error / 5


def test_recorded_signals_are_consistent(arm, reach, feedback_only):
    """y = FK(q), y' = J q', e_learn = Eq. (10) from the recorded errors, and the reference is recorded as given."""
    ex = feedback_only
    K = reach.n_samples
    assert len(ex.t) == K and ex.diverged is None
    np.testing.assert_array_equal(ex.t, reach.t)
    np.testing.assert_array_equal(ex.y_d, reach.y)
    np.testing.assert_array_equal(ex.yd_d, reach.yd)
    for k in range(0, K, 17):
        y, yd, J = arm.task_state(ex.q[k], ex.v[k])
        np.testing.assert_allclose(ex.y[k], y, atol=1e-12)
        np.testing.assert_allclose(ex.yd[k], yd, atol=1e-12)
        e = learning_error(pseudo_inverse(J), ex.y_d[k] - ex.y[k], ex.yd_d[k] - ex.yd[k], 20.0, 10.0)
        np.testing.assert_allclose(ex.e_learn[k], e, atol=1e-10)
    np.testing.assert_allclose(ex.tracking_error, np.linalg.norm(ex.y_d - ex.y, axis=1))
    assert ex.rms_error == pytest.approx(np.sqrt(np.mean(ex.tracking_error**2)))
    assert ex.max_error == pytest.approx(ex.tracking_error.max())
    np.testing.assert_array_equal(ex.q[0], arm.inverse_kinematics(Y0, SEED))
    np.testing.assert_array_equal(ex.v[0], 0.0)


def test_no_wall_means_no_force_and_no_impulse(feedback_only):
    """Without a wall the recorded contact force and impulse are zero."""
    np.testing.assert_array_equal(feedback_only.force, 0.0)
    assert feedback_only.impulse == 0.0


def test_wall_on_the_path_pushes_only_while_in_contact(arm, q0, reach, feedback_only):
    """A wall across the reach yields a force along its normal and a positive impulse, and no force while every
    link tip is clearly on the free side."""
    assert feedback_only.y[:, 0].max() > 1.7  # free motion would cross the wall at x = 1.6
    wall = Wall(point=(1.6, 1.5), normal=(-1.0, 0.0), stiffness=1e5, damping=200.0)
    ex = execute(arm, q0, reach, np.zeros((reach.n_samples, 3)), LOW, SIM, wall=wall)
    assert ex.diverged is None
    magnitude = np.linalg.norm(ex.force, axis=1)
    assert ex.impulse > 0.0 and np.count_nonzero(magnitude) > 0
    n = np.array(wall.normal)
    np.testing.assert_allclose(ex.force @ n, magnitude, rtol=1e-12)  # along +n: pushes the arm out
    # all forces point the same way, so the impulse is the integral of the recorded mean force
    assert ex.impulse == pytest.approx(impulse(ex.force, reach.dt), rel=1e-9)
    # tips farther than a step's worth of travel from the wall cannot touch it during that step
    clearance = np.array([wall.signed_distance(arm.points(q)[1:]).min() for q in ex.q])
    tip_speed = np.array([max(np.linalg.norm(J @ v) for J in _tip_jacobians(arm, q)) for q, v in zip(ex.q, ex.v)])
    far = clearance > 2 * tip_speed * reach.dt + 0.01
    assert far.sum() > reach.n_samples // 2
    np.testing.assert_array_equal(ex.force[far], 0.0)
    # the wall stops the end effector near its surface
    assert ex.y[:, 0].max() < 1.6 + 0.02


def _tip_jacobians(arm, q):
    pin.computeJointJacobians(arm.model, arm.data, q)
    pin.framesForwardKinematics(arm.model, arm.data, q)
    return arm.tip_jacobians()


def test_divergence_is_reported_not_raised(arm, q0, reach):
    """Absurd gains (kp = 1e7) with one physics step per control step diverge: Execution.diverged says why and
    every recorded array is truncated at the step it happened."""
    ex = execute(arm, q0, reach, np.zeros((reach.n_samples, 3)), Gains(kp=1e7), SimParams(dt=0.01, substeps=1))
    assert isinstance(ex.diverged, str) and ex.diverged
    K = len(ex.t)
    assert 1 <= K < reach.n_samples
    for name in ARRAYS:
        assert getattr(ex, name).shape[0] == K, name
    np.testing.assert_array_equal(ex.t, reach.t[:K])


def test_recorded_arrays_are_read_only(feedback_only):
    """Every array of an Execution is read-only."""
    for name in ARRAYS:
        with pytest.raises(ValueError):
            getattr(feedback_only, name)[0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        feedback_only.impulse = 1.0


def test_execution_does_not_alias_the_feedforward_input(arm, q0):
    """Changing the tau_f array after an execution does not change what it recorded."""
    tau_f = np.full((20, 3), 0.1)
    ex = execute(arm, q0, _hold(arm.forward_kinematics(q0), 20), tau_f, LOW)
    tau_f[:] = 5.0
    np.testing.assert_array_equal(ex.tau_f, 0.1)


def test_empty_execution_errors_are_nan():
    """An execution with no samples reports NaN errors rather than raising."""
    z2, z3 = np.zeros((0, 2)), np.zeros((0, 3))
    ex = Execution(np.zeros(0), z2, z2, z2, z2, z3, z3, z3, z3, z3, z3, z2, 0.0, "diverged at once")
    assert np.isnan(ex.rms_error) and np.isnan(ex.max_error)


def test_mismatched_reference_step_or_feedforward_shape_raises(arm, q0):
    """A reference sampled at another step than sim.dt, or tau_f of the wrong shape, raises ParameterError."""
    ref = _hold(arm.forward_kinematics(q0), 20, dt=0.02)
    with pytest.raises(ParameterError):
        execute(arm, q0, ref, np.zeros((20, 3)), LOW, SimParams(dt=0.01))
    ref = _hold(arm.forward_kinematics(q0), 20)
    with pytest.raises(ParameterError):
        execute(arm, q0, ref, np.zeros((19, 3)), LOW)
    with pytest.raises(ParameterError):
        execute(arm, q0, ref, np.zeros((20, 2)), LOW)


@pytest.mark.parametrize("kwargs", [{"dt": 0.0}, {"dt": 0.2}, {"dt": float("nan")}, {"substeps": 0}, {"substeps": 101}])
def test_invalid_sim_parameters_raise_parameter_error(kwargs):
    """A control step outside [1e-4, 0.1] s or substeps outside [1, 100] raise ParameterError."""
    with pytest.raises(ParameterError):
        SimParams(**kwargs)


def test_physics_step_is_control_step_over_substeps():
    """h = dt / substeps (Sec. 3: a 0.01 s control step)."""
    assert SimParams(dt=0.01, substeps=10).h == pytest.approx(1e-3)
    assert SimParams().dt == 0.01


def test_a_batch_gives_each_execution_the_numbers_it_has_alone(arm, q0):
    """execute_batch of B different references, TPs, gains and walls equals B separate executions."""
    from cmp.contact import Wall
    from cmp.simulation import execute_batch

    refs = [reach_and_return([1.0, 1.5], goal, 1.0, 0.01) for goal in ([1.6, 1.5], [1.0, 2.0], [0.6, 1.2])]
    rng = np.random.default_rng(0)
    tau_f = rng.normal(scale=2.0, size=(3, refs[0].n_samples, 3))
    gains = [Gains(kp=100, kd=20), Gains(kp=150, kd=25, kn=1.0), Gains(kp=80, kd=15)]
    walls = [None, Wall(point=(1.0, 1.8), normal=(0.0, -1.0)), None]
    batch = execute_batch(arm, q0, refs, tau_f, gains, SimParams(), walls)
    for b in range(3):
        alone = execute(arm, q0, refs[b], tau_f[b], gains[b], SimParams(), walls[b])
        for name in ("y", "q", "v", "a", "tau", "e_learn", "force"):
            np.testing.assert_allclose(getattr(batch[b], name), getattr(alone, name), rtol=0, atol=1e-12)
        assert batch[b].impulse == pytest.approx(alone.impulse, rel=1e-12, abs=1e-12)
    assert batch[1].impulse > 0 and batch[0].impulse == 0


def test_a_diverging_member_does_not_disturb_the_rest_of_its_batch(arm, q0):
    """One absurd controller in a batch diverges alone; its neighbours run as they would alone."""
    from cmp.simulation import execute_batch

    ref = reach_and_return([1.0, 1.5], [1.5, 1.5], 1.0, 0.01)
    zeros = np.zeros((2, ref.n_samples, 3))
    sim = SimParams(substeps=1)
    good, bad = execute_batch(arm, q0, [ref, ref], zeros, [Gains(), Gains(kp=1e7, kd=1e5)], sim)
    assert bad.diverged is not None and len(bad.t) < ref.n_samples
    alone = execute(arm, q0, ref, zeros[0], Gains(), sim)
    assert good.diverged is None
    np.testing.assert_allclose(good.y, alone.y, rtol=0, atol=1e-12)


def test_null_space_learning_stays_finite_without_task_feedback(arm):
    """Kp = Kd = 0 leaves the null space's learning rate undefined as a ratio: the task's own rates apply,
    and the recorded errors of Eq. (10) are finite and of the size of the task's."""
    from cmp.experiments import ReachingScenario

    sc = ReachingScenario(n_targets=1)
    c = sc.primitive(sc.targets()[0], arm.n)
    q0 = sc.initial_configuration(arm)
    ex = c.execute(arm, q0, gains=Gains(kp=0.0, kd=0.0, kn=2.0, kq=20.0))
    assert np.all(np.isfinite(ex.e_learn)) and np.abs(ex.e_learn).max() < 1e4


def test_rms_limit_stops_exactly_the_executions_that_miss_it_and_leaves_the_rest_unchanged(arm, q0):
    """With rms_limit, an execution stops early iff its full run's RMS error exceeds the limit; the
    others (and the stopped ones up to where they stop) have the numbers they have without it."""
    from cmp.simulation import execute_batch, execute_batch_stepwise

    ref = reach_and_return([1.0, 1.5], [1.8, 1.5], 1.0, 0.01)
    gains = [Gains(kp=kp, kd=20.0) for kp in (50.0, 100.0, 400.0, 1600.0, 6400.0)]
    zeros = np.zeros((len(gains), ref.n_samples, 3))
    full = execute_batch(arm, q0, [ref] * len(gains), zeros, gains, SIM)
    errors = np.array([ex.rms_error for ex in full])
    limit = float(np.median(errors))  # the middle one meets it exactly and must run to the end
    steps = execute_batch_stepwise(arm, q0, [ref] * len(gains), zeros, gains, SIM, rms_limit=limit)
    while True:
        try:
            next(steps)
        except StopIteration as finished:
            limited = finished.value
            break
    for ex, alone, err in zip(limited, full, errors):
        assert (ex.diverged is not None) == (err > limit)
        assert (len(ex.t) < ref.n_samples) == (err > limit)
        np.testing.assert_array_equal(ex.y, alone.y[: len(ex.t)])
        np.testing.assert_array_equal(ex.tau, alone.tau[: len(ex.t)])
    assert sum(ex.diverged is not None for ex in limited) == 2
    assert all("RMS error" in ex.diverged for ex in limited if ex.diverged is not None)


def test_a_stopped_execution_ends_where_it_stopped_and_the_callers_start_is_left_alone(arm, q0):
    """q_end of an execution that stops early is the state after its last step: the posture the
    full run records next. The batch never writes into the caller's start postures (B, n)."""
    from cmp.learning import drain
    from cmp.simulation import execute_batch, execute_batch_stepwise

    ref = reach_and_return([1.0, 1.5], [1.8, 1.5], 1.0, 0.01)
    gains = [Gains(kp=kp, kd=20.0) for kp in (50.0, 400.0, 6400.0)]
    zeros = np.zeros((len(gains), ref.n_samples, 3))
    starts = np.tile(q0, (len(gains), 1))
    given = starts.copy()
    full = execute_batch(arm, starts, [ref] * len(gains), zeros, gains, SIM)
    limit = float(np.median([ex.rms_error for ex in full]))
    limited = drain(execute_batch_stepwise(arm, starts, [ref] * len(gains), zeros, gains, SIM, rms_limit=limit))
    np.testing.assert_array_equal(starts, given)
    stopped = [(ex, alone) for ex, alone in zip(limited, full) if ex.diverged is not None]
    assert stopped
    for ex, alone in stopped:
        np.testing.assert_array_equal(ex.q_end, alone.q[len(ex.t)])
