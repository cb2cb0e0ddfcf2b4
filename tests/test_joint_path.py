"""The joint path that realises y_d: exact task position, analytic derivatives, posture kept."""

import numpy as np
import pytest

from cmp.arm import ArmParams, PlanarArm
from cmp.errors import ParameterError
from cmp.experiments import ReachingScenario
from cmp.joint_path import PostureParams, posture_return, resolve


@pytest.fixture(scope="module")
def case():
    sc = ReachingScenario()
    arm = PlanarArm(sc.arm)
    q0 = sc.initial_configuration(arm)
    ref = sc.primitive(sc.targets()[5], arm.n).reference
    return arm, q0, ref, resolve(arm, q0, ref, PostureParams())


def test_the_joint_path_places_the_end_effector_on_y_d(case):
    """f(q_d) = y_d at every sample, to 1e-11 m."""
    arm, _, ref, path = case
    y = np.array([arm.forward_kinematics(q) for q in path.q])
    np.testing.assert_allclose(y, ref.y, atol=1e-11)
    assert path.task_error < 1e-11


def test_velocity_and_acceleration_are_the_analytic_derivatives(case):
    """J q_d' = y_d' and J q_d'' + J' q_d' = y_d'' hold to rounding, and both agree with central
    differences of the path itself (second-order accurate at the 0.01 s step)."""
    arm, _, ref, path = case
    for k in range(0, len(path.q), 13):
        J = arm.jacobian(path.q[k])
        Jd = arm.jacobian_time_variation(path.q[k], path.v[k])
        np.testing.assert_allclose(J @ path.v[k], ref.yd[k], atol=1e-9)
        np.testing.assert_allclose(J @ path.a[k] + Jd @ path.v[k], ref.ydd[k], atol=1e-8)
    dt = ref.dt
    v_fd = (path.q[2:] - path.q[:-2]) / (2 * dt)
    a_fd = (path.v[2:] - path.v[:-2]) / (2 * dt)
    assert np.abs(v_fd - path.v[1:-1]).max() < 1e-2 * np.abs(path.v).max()
    assert np.abs(a_fd - path.a[1:-1]).max() < 3e-2 * np.abs(path.a).max()


def test_the_path_returns_to_the_rest_posture(case):
    """A reach and return ends where it began in joint space too (within 10 mrad at the last sample,
    one step before the period closes; 0.1 rad is the acceptance), and the elbow never flips: every
    joint stays within 1 rad of its start."""
    _, q0, _, path = case
    assert posture_return(path.q) < 1e-2
    assert np.abs(path.q - q0).max() < 1.0


def test_with_no_posture_rate_the_path_is_the_pseudo_inverse_solution():
    """k_0 = 0 leaves no null-space velocity: q_d' = J# y_d' at every sample (minimum-norm IK)."""
    sc = ReachingScenario()
    arm = PlanarArm(sc.arm)
    q0 = sc.initial_configuration(arm)
    ref = sc.primitive(sc.targets()[2], arm.n).reference
    path = resolve(arm, q0, ref, PostureParams(rate=0.0))
    for k in range(0, len(path.q), 17):
        J = arm.jacobian(path.q[k])
        np.testing.assert_allclose(path.v[k], np.linalg.pinv(J) @ ref.yd[k], atol=1e-10)


def test_a_path_through_a_singularity_is_refused():
    """A task path that stretches the arm straight raises ParameterError rather than exploding."""
    from cmp.trajectory import reach_and_return

    arm = PlanarArm(ArmParams())
    q0 = arm.inverse_kinematics([1.0, 1.5], (2.4, -1.7, -0.5))
    ref = reach_and_return([1.0, 1.5], [3.0 / np.sqrt(2), 3.0 / np.sqrt(2)], 2.0, 0.01)
    with pytest.raises(ParameterError):
        resolve(arm, q0, ref, PostureParams())


def test_posture_rate_must_be_in_range():
    with pytest.raises(ParameterError):
        PostureParams(rate=-1.0)


def test_a_fine_control_step_interpolates_the_path_integrated_at_the_posture_step():
    """At 1 kHz the path is integrated at 10 ms and interpolated: it stays within 1e-4 rad of the
    path integrated at 1 ms itself and its velocity within 0.1 % of the largest, within 0.1 mm of
    y_d, and its nodes are the 10 ms path's own samples."""
    from cmp.learning import CMPParams, CompliantMovementPrimitive
    from cmp.simulation import SimParams

    sc = ReachingScenario()
    arm = PlanarArm(sc.arm)
    q0 = sc.initial_configuration(arm)
    dmp = sc.primitive(sc.targets()[5], arm.n).dmp
    fine = CompliantMovementPrimitive(dmp, arm.n, CMPParams(sim=SimParams(dt=0.001, substeps=1)))
    path = fine.joint_path(arm, q0)
    direct = resolve(arm, q0, fine.reference, PostureParams())
    assert path.q.shape == direct.q.shape == (2000, arm.n)
    np.testing.assert_allclose(path.q, direct.q, atol=1e-4)
    np.testing.assert_allclose(path.v, direct.v, atol=1e-3 * np.abs(direct.v).max())
    y = np.array([arm.forward_kinematics(q) for q in path.q[::7]])
    np.testing.assert_allclose(y, fine.reference.y[::7], atol=1e-4)
    coarse = resolve(arm, q0, dmp.rollout(0.01, 201), PostureParams())
    np.testing.assert_allclose(path.q[::10], coarse.q[:200], atol=1e-12)
    np.testing.assert_allclose(path.v[::10], coarse.v[:200], atol=1e-12)


def test_interpolation_refuses_samples_beyond_the_last_node(case):
    _, _, _, path = case
    from cmp.joint_path import interpolate

    with pytest.raises(ParameterError):
        interpolate(path, 0.01, 10, 10 * len(path.q))


def test_paths_resolved_in_lockstep_are_the_paths_resolved_one_at_a_time(arm):
    """resolve_batch over several references (the reaching's targets) gives each the path resolve gives
    it alone, to the last bit; batch_steps resolves a batch's missing paths that way."""
    from cmp.experiments import ReachingScenario
    from cmp.joint_path import resolve_batch
    from cmp.learning import batch_steps

    sc = ReachingScenario(n_targets=3)
    q0 = sc.initial_configuration(arm)
    cmps = [sc.primitive(t, arm.n) for t in sc.targets()]
    alone = [resolve(arm, q0, c.reference, PostureParams()) for c in cmps]
    together = resolve_batch(arm, np.tile(q0, (3, 1)), [c.reference for c in cmps], PostureParams())
    for a, b in zip(alone, together):
        for name in ("q", "v", "a"):
            np.testing.assert_array_equal(getattr(b, name), getattr(a, name))
        assert b.task_error == a.task_error
    batch_steps(cmps, arm, q0)  # a generator: its paths are resolved when it is made
    for c, a in zip(cmps, alone):
        np.testing.assert_array_equal(c.joint_path(arm, q0).q, a.q)
