"""The Pinocchio planar arm: kinematics, dynamics, energy, inertia scaling and inverse kinematics."""

import numpy as np
import pinocchio as pin
import pytest

from cmp.arm import ArmParams, PlanarArm
from cmp.errors import ParameterError

RNG = np.random.default_rng(42)
Q_SAMPLES = RNG.uniform(-np.pi, np.pi, size=(6, 3))
V_SAMPLES = RNG.uniform(-2.0, 2.0, size=(6, 3))


@pytest.fixture(scope="module")
def heavy_arm():
    return PlanarArm(ArmParams(gravity=True))


@pytest.mark.parametrize("n_links, length", [(2, 1.0), (3, 1.0), (5, 0.4)])
def test_stretched_arm_reaches_n_times_link_length_along_x(n_links, length):
    """q = 0 puts the end effector at (n l, 0)."""
    arm = PlanarArm(ArmParams(n_links=n_links, link_length=length))
    np.testing.assert_allclose(arm.forward_kinematics(np.zeros(n_links)), [n_links * length, 0.0], atol=1e-14)
    assert arm.params.reach == pytest.approx(n_links * length)


def test_first_joint_at_quarter_turn_points_the_arm_up(arm):
    """q = (pi/2, 0, 0) puts the end effector at (0, 3)."""
    np.testing.assert_allclose(arm.forward_kinematics(np.array([np.pi / 2, 0.0, 0.0])), [0.0, 3.0], atol=1e-14)


def test_forward_kinematics_matches_the_planar_chain_formula(arm):
    """y = sum_i l (cos, sin)(q_1 + ... + q_i)."""
    for q in Q_SAMPLES:
        s = np.cumsum(q)
        np.testing.assert_allclose(arm.forward_kinematics(q), [np.cos(s).sum(), np.sin(s).sum()], atol=1e-13)


def test_points_are_base_joints_and_end_effector(arm):
    """points(q) starts at the base, ends at the end effector, and consecutive points are one link apart."""
    q = Q_SAMPLES[0]
    p = arm.points(q)
    assert p.shape == (4, 2)
    np.testing.assert_allclose(p[0], 0.0, atol=1e-15)
    np.testing.assert_allclose(p[-1], arm.forward_kinematics(q), atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(np.diff(p, axis=0), axis=1), 1.0, atol=1e-13)


@pytest.mark.parametrize("n_links, length", [(2, 1.0), (3, 1.0), (5, 0.4)])
def test_points_along_a_path_equal_pinocchio_at_every_posture(n_links, length):
    """points_along (closed form) is Pinocchio's points(q) at each of K postures."""
    arm = PlanarArm(ArmParams(n_links=n_links, link_length=length))
    qs = RNG.uniform(-np.pi, np.pi, size=(7, n_links))
    along = arm.points_along(qs)
    assert along.shape == (7, n_links + 1, 2)
    np.testing.assert_allclose(along, [arm.points(q) for q in qs], rtol=0, atol=1e-13)


def test_jacobian_equals_finite_differences_of_forward_kinematics(arm):
    """J(q) = dy/dq by central differences."""
    eps = 1e-6
    for q in Q_SAMPLES:
        fd = np.stack(
            [
                (arm.forward_kinematics(q + eps * e) - arm.forward_kinematics(q - eps * e)) / (2 * eps)
                for e in np.eye(3)
            ],
            axis=1,
        )
        np.testing.assert_allclose(arm.jacobian(q), fd, atol=1e-8)


def test_task_state_is_consistent_with_kinematics(arm):
    """task_state returns y = FK(q), y' = J v and J."""
    for q, v in zip(Q_SAMPLES, V_SAMPLES):
        y, yd, J = arm.task_state(q, v)
        np.testing.assert_allclose(y, arm.forward_kinematics(q), atol=1e-14)
        np.testing.assert_allclose(J, arm.jacobian(q), atol=1e-14)
        np.testing.assert_allclose(yd, J @ v, atol=1e-14)


def test_position_and_jacobian_are_task_states_numbers_exactly(arm):
    """position_and_jacobian (one frame's pass) gives task_state's y and J to the last bit."""
    for q in Q_SAMPLES:
        y, _, J = arm.task_state(q, np.zeros(3))
        y2, J2 = arm.position_and_jacobian(q)
        np.testing.assert_array_equal(y2, y)
        np.testing.assert_array_equal(J2, J)


@pytest.mark.parametrize("n_links, length", [(2, 1.3), (3, 1.0), (5, 0.4)])
def test_link_tips_and_their_jacobians_are_pinocchios_numbers_exactly(n_links, length):
    """link_tips (a batch at once) and tip_jacobians_at give Pinocchio's frame placements and world-aligned
    frame Jacobians of every link tip to the last bit, for batches of any size (the wall contact uses them)."""
    arm = PlanarArm(ArmParams(n_links=n_links, link_length=length))
    rng = np.random.default_rng(n_links)
    for B in (1, 2, 7, 300):
        qs = rng.uniform(-4.0, 4.0, (B, n_links)) * rng.choice([1.0, 1e-3, 10.0], (B, 1))
        for q, tips in zip(qs, arm.link_tips(qs)):
            pin.framesForwardKinematics(arm.model, arm.data, q)
            pin.computeJointJacobians(arm.model, arm.data, q)
            np.testing.assert_array_equal(tips, [arm.data.oMf[f].translation[:2] for f in arm.tips])
            np.testing.assert_array_equal(arm.tip_jacobians_at(tips), np.array(arm.tip_jacobians()))


def test_mass_matrix_is_pinocchios_upper_triangle_mirrored(arm):
    """M(q) is CRBA's upper triangle with its mirror image below, the same numbers on both sides."""
    for q in Q_SAMPLES:
        M, upper = arm.mass_matrix(q), np.triu(pin.crba(arm.model, arm.data, q))
        np.testing.assert_array_equal(np.triu(M), upper)
        np.testing.assert_array_equal(M, M.T)


def test_task_acceleration_equals_second_time_derivative_of_position(arm):
    """y'' = J a + J' v matches finite differences of y along q(t) = q + v t + a t^2 / 2."""
    eps = 1e-4
    for q, v in zip(Q_SAMPLES, V_SAMPLES):
        a = RNG.normal(size=3)
        y = [arm.forward_kinematics(q + v * t + a * t**2 / 2) for t in (-eps, 0.0, eps)]
        fd = (y[2] - 2 * y[1] + y[0]) / eps**2
        np.testing.assert_allclose(arm.task_acceleration(q, v, a), fd, atol=1e-5)


@pytest.mark.parametrize("gravity", [False, True])
def test_rnea_inverts_aba(gravity):
    """RNEA(q, v, ABA(q, v, tau)) = tau."""
    arm = PlanarArm(ArmParams(gravity=gravity))
    for q, v in zip(Q_SAMPLES, V_SAMPLES):
        tau = RNG.normal(scale=5.0, size=3)
        np.testing.assert_allclose(arm.inverse_dynamics(q, v, arm.forward_dynamics(q, v, tau)), tau, atol=1e-10)


def test_mass_matrix_is_symmetric_positive_definite_and_matches_rnea(arm):
    """M(q) is SPD and M(q) a = RNEA(q, 0, a) without gravity."""
    for q in Q_SAMPLES:
        M = arm.mass_matrix(q)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0.0
        a = RNG.normal(size=3)
        np.testing.assert_allclose(M @ a, arm.inverse_dynamics(q, np.zeros(3), a), atol=1e-12)


def test_kinetic_energy_is_half_v_m_v(arm):
    """Without gravity the energy is 1/2 v^T M(q) v."""
    for q, v in zip(Q_SAMPLES, V_SAMPLES):
        assert arm.energy(q, v) == pytest.approx(0.5 * v @ arm.mass_matrix(q) @ v, rel=1e-12)


@pytest.mark.parametrize("gravity", [False, True])
def test_energy_is_conserved_under_zero_torque(gravity):
    """Free motion under small-step symplectic Euler keeps the total energy within 0.5 % over one second."""
    arm = PlanarArm(ArmParams(gravity=gravity))
    q, v, h = np.array([0.3, -0.5, 0.8]), np.array([1.0, -0.5, 0.7]), 1e-4
    E0 = arm.energy(q, v)
    drift = 0.0
    for _ in range(10_000):
        v = v + arm.forward_dynamics(q, v, np.zeros(3)) * h
        q = q + v * h
        drift = max(drift, abs(arm.energy(q, v) - E0))
    assert drift < 5e-3 * abs(E0)
    assert np.abs(v).max() > 0.1  # it really moved


def test_gravity_off_needs_no_holding_torque(arm):
    """Without gravity RNEA(q, 0, 0) = 0 for every posture."""
    for q in Q_SAMPLES:
        np.testing.assert_allclose(arm.inverse_dynamics(q, np.zeros(3), np.zeros(3)), 0.0, atol=1e-14)


def test_gravity_on_holding_torque_has_the_static_known_answer(heavy_arm):
    """With gravity the stretched horizontal arm needs tau_j = g m sum_{i >= j} x_com,i about joint j."""
    tau = heavy_arm.inverse_dynamics(np.zeros(3), np.zeros(3), np.zeros(3))
    g, m = 9.81, 1.0
    np.testing.assert_allclose(tau, [g * m * (0.5 + 1.5 + 2.5), g * m * (0.5 + 1.5), g * m * 0.5], rtol=1e-12)
    # pointing straight up, gravity exerts no moment
    np.testing.assert_allclose(
        heavy_arm.inverse_dynamics(np.array([np.pi / 2, 0, 0]), np.zeros(3), np.zeros(3)), 0.0, atol=1e-12
    )


def test_inertia_scale_changes_rotational_inertia_only(arm):
    """inertia_scale s adds (s - 1) I_c C to M (C_ij = n - max(i, j)); masses and gravity torques stay the same."""
    s = 5.0
    scaled = arm.with_params(inertia_scale=s)
    I_c = arm.params.rotational_inertia
    idx = np.arange(3)
    C = 3 - np.maximum(idx[:, None], idx[None, :])
    for q in Q_SAMPLES:
        np.testing.assert_allclose(scaled.mass_matrix(q) - arm.mass_matrix(q), (s - 1) * I_c * C, atol=1e-12)
    assert pin.computeTotalMass(scaled.model) == pytest.approx(pin.computeTotalMass(arm.model))
    g1, g5 = PlanarArm(ArmParams(gravity=True)), PlanarArm(ArmParams(gravity=True, inertia_scale=s))
    for q in Q_SAMPLES:
        np.testing.assert_allclose(
            g5.inverse_dynamics(q, np.zeros(3), np.zeros(3)),
            g1.inverse_dynamics(q, np.zeros(3), np.zeros(3)),
            atol=1e-12,
        )


def test_mass_scale_scales_the_mass_matrix_and_gravity_exactly():
    """mass_scale k multiplies masses and rotational inertias, hence M(q) and the gravity torques, by k."""
    k = 2.5
    base, heavy = PlanarArm(ArmParams(gravity=True)), PlanarArm(ArmParams(gravity=True, mass_scale=k))
    assert pin.computeTotalMass(heavy.model) == pytest.approx(k * pin.computeTotalMass(base.model))
    for q in Q_SAMPLES:
        np.testing.assert_allclose(heavy.mass_matrix(q), k * base.mass_matrix(q), rtol=1e-12)
        np.testing.assert_allclose(
            heavy.inverse_dynamics(q, np.zeros(3), np.zeros(3)),
            k * base.inverse_dynamics(q, np.zeros(3), np.zeros(3)),
            rtol=1e-12,
            atol=1e-12,
        )


def test_default_link_is_a_slender_rod():
    """Without link_inertia the rotational inertia about the CoM is m l^2 / 12 (times the scales)."""
    p = ArmParams(link_mass=2.0, link_length=0.6, inertia_scale=3.0, mass_scale=1.5)
    assert p.rotational_inertia == pytest.approx(2.0 * 0.36 / 12 * 3.0 * 1.5)
    assert p.mass == pytest.approx(3.0)
    assert ArmParams(link_inertia=0.2, inertia_scale=2.0).rotational_inertia == pytest.approx(0.4)


def test_with_params_builds_an_independent_arm(arm):
    """with_params returns a new arm with its own model and data; the original is unchanged."""
    other = arm.with_params(inertia_scale=5.0)
    assert other.model is not arm.model and other.data is not arm.data
    assert arm.params.inertia_scale == 1.0 and other.params.inertia_scale == 5.0


@pytest.mark.parametrize("target", [(1.0, 1.5), (2.0, 1.5), (0.3, -1.2), (-1.5, 0.5)])
def test_inverse_kinematics_reaches_the_point(arm, target):
    """IK from the elbow-up seed places the end effector at the requested point."""
    q = arm.inverse_kinematics(np.array(target), np.array([2.4, -1.7, -0.5]))
    np.testing.assert_allclose(arm.forward_kinematics(q), target, atol=1e-9)


def test_inverse_kinematics_out_of_reach_raises_parameter_error(arm):
    """A point farther than n l from the base raises ParameterError."""
    with pytest.raises(ParameterError):
        arm.inverse_kinematics(np.array([3.0, 0.5]), np.zeros(3))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n_links": 1},
        {"n_links": 13},
        {"n_links": 3.0},
        {"link_length": 0.0},
        {"link_mass": -1.0},
        {"com_ratio": 1.5},
        {"inertia_scale": 0.0},
        {"mass_scale": float("nan")},
        {"g": -9.81},
        {"link_inertia": 0.0},
        {"link_inertia": float("inf")},
    ],
)
def test_invalid_arm_parameters_raise_parameter_error(kwargs):
    """Out-of-range geometry, masses, scales or gravity raise ParameterError."""
    with pytest.raises(ParameterError):
        ArmParams(**kwargs)
