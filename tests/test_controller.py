"""The task-space controller of Eq. (8) with its null-space posture term: pseudo-inverse, projector, law, gains."""

import numpy as np
import pytest

from cmp.arm import PlanarArm
from cmp.controller import Gains
from cmp.errors import ParameterError
from cmp.reference_forms import control_law, learning_error, null_space_projector, pseudo_inverse

RNG = np.random.default_rng(7)
JACOBIANS = [RNG.normal(size=(2, n)) for n in (2, 3, 3, 4, 7)] + [PlanarArm().jacobian(np.array([2.4, -1.7, -0.5]))]
JACOBIANS += [RNG.normal(size=(3, n)) for n in (3, 6, 7)]  # a 3-D task


@pytest.mark.parametrize("J", JACOBIANS)
def test_pseudo_inverse_equals_numpy_pinv(J):
    """J# = J^T (J J^T)^-1 equals np.linalg.pinv for a full-rank d x n Jacobian."""
    np.testing.assert_allclose(pseudo_inverse(J), np.linalg.pinv(J), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("J", JACOBIANS)
def test_pseudo_inverse_is_a_right_inverse(J):
    """J J# = I (d x d)."""
    np.testing.assert_allclose(J @ pseudo_inverse(J), np.eye(len(J)), atol=1e-12)


@pytest.mark.parametrize("J", JACOBIANS)
def test_null_space_projector_is_an_orthogonal_projector_onto_the_kernel(J):
    """N = I - J# J satisfies J N = 0, N N = N, N = N^T, and has rank n - d."""
    N = null_space_projector(J, pseudo_inverse(J))
    np.testing.assert_allclose(J @ N, 0.0, atol=1e-12)
    np.testing.assert_allclose(N @ N, N, atol=1e-12)
    np.testing.assert_allclose(N, N.T, atol=1e-12)
    assert np.trace(N) == pytest.approx(J.shape[1] - J.shape[0])


def test_pseudo_inverse_of_a_singular_jacobian_stays_finite():
    """A rank-deficient J (stretched arm) is regularised: J# is finite, not a division by zero."""
    J = PlanarArm().jacobian(np.zeros(3))
    assert np.linalg.matrix_rank(J) == 1
    assert np.all(np.isfinite(pseudo_inverse(J)))


def _frame(J):
    Jp = pseudo_inverse(J)
    return Jp, null_space_projector(J, Jp)


def test_control_law_gives_the_feedforward_when_errors_and_velocity_vanish():
    """e = e' = e'' = 0 and q = q_d, q' = q_d': tau = tau_f exactly, whatever the gains."""
    tau_f = np.array([1.5, -0.25, 3.0])
    for J in JACOBIANS[1:3]:
        Jp, N = _frame(J)
        z = np.zeros(2)
        tau = control_law(
            Jp, N, z, z, z, np.zeros(3), np.zeros(3), tau_f, Gains(kp=500.0, kd=50.0, ki=3.0, kn=7.0, kq=9.0)
        )
        np.testing.assert_array_equal(tau, tau_f)


def test_control_law_maps_the_task_force_through_the_pseudo_inverse():
    """J (tau - tau_f) = Kp e + Kd e' + Ki e'' : the null-space term produces no task force."""
    gains = Gains(kp=120.0, kd=15.0, ki=0.5, kn=4.0, kq=30.0)
    for J in JACOBIANS:
        d, n = J.shape
        Jp, N = _frame(J)
        e, e_d, e_dd, v, tau_f = (
            RNG.normal(size=d),
            RNG.normal(size=d),
            RNG.normal(size=d),
            RNG.normal(size=n),
            RNG.normal(size=n),
        )
        dq = RNG.normal(size=n)
        tau = control_law(Jp, N, e, e_d, e_dd, dq, v, tau_f, gains)
        np.testing.assert_allclose(J @ (tau - tau_f), 120.0 * e + 15.0 * e_d + 0.5 * e_dd, atol=1e-10)
        expected = Jp @ (120.0 * e + 15.0 * e_d + 0.5 * e_dd) + N @ (30.0 * dq + 4.0 * v) + tau_f
        np.testing.assert_allclose(tau, expected, atol=1e-12)


def test_acceleration_gain_off_ignores_the_acceleration_error():
    """ki = 0: the acceleration error has no effect on the torque."""
    Jp, N = _frame(JACOBIANS[2])
    args = (np.ones(2), np.ones(2))
    a = control_law(Jp, N, *args, np.zeros(2), np.zeros(3), -np.ones(3), np.zeros(3), Gains(ki=0.0))
    b = control_law(Jp, N, *args, np.array([1e3, -1e3]), np.zeros(3), -np.ones(3), np.zeros(3), Gains(ki=0.0))
    np.testing.assert_array_equal(a, b)


def test_null_space_term_dissipates_power_without_a_joint_path():
    """Without a joint path (dq = 0, dv = -q') the null-space part -N Kn q' never adds energy."""
    gains = Gains(kp=0.0, kd=0.0, kn=3.0, kq=50.0)
    for J in JACOBIANS:
        z, n = np.zeros(len(J)), J.shape[1]
        Jp, N = _frame(J)
        for _ in range(50):
            v = RNG.normal(size=n)
            tau = control_law(Jp, N, z, z, z, np.zeros(n), -v, np.zeros(n), gains)
            assert v @ tau <= 1e-12
        # and it damps pure self-motion: a velocity in the null space is opposed
        v_null = N @ RNG.normal(size=n)
        if np.linalg.norm(v_null) > 1e-9:
            assert v_null @ control_law(Jp, N, z, z, z, np.zeros(n), -v_null, np.zeros(n), gains) < 0


def test_scaled_gains_keep_the_damping_ratio():
    """scaled(s) multiplies kp, kq by s^2 and kd, kn by s: kd / sqrt(kp) is unchanged, ki stays."""
    g = Gains(kp=100.0, kd=20.0, ki=0.3, kn=2.0, kq=10.0)
    s = g.scaled(7.0)
    assert (s.kp, s.kd, s.ki, s.kn, s.kq) == pytest.approx((4900.0, 140.0, 0.3, 14.0, 490.0))
    assert s.kd / np.sqrt(s.kp) == pytest.approx(g.kd / np.sqrt(g.kp))
    assert s.kn / np.sqrt(s.kq) == pytest.approx(g.kn / np.sqrt(g.kq))


def test_posture_term_pulls_the_null_space_towards_the_joint_path():
    """With q behind q_d in the null space only, the torque's null-space part points along N (q_d - q)."""
    gains = Gains(kp=0.0, kd=0.0, kn=0.0, kq=40.0)
    for J in JACOBIANS:
        z, n = np.zeros(len(J)), J.shape[1]
        Jp, N = _frame(J)
        dq = N @ RNG.normal(size=n)
        tau = control_law(Jp, N, z, z, z, dq, np.zeros(n), np.zeros(n), gains)
        np.testing.assert_allclose(tau, 40.0 * dq, atol=1e-10)
        np.testing.assert_allclose(J @ tau, 0.0, atol=1e-9)


@pytest.mark.parametrize(
    "kwargs", [{"kp": -1.0}, {"kd": float("nan")}, {"ki": float("inf")}, {"kn": 1.1e7}, {"kp": "100"}, {"kd": None}]
)
def test_invalid_gains_raise_parameter_error(kwargs):
    """Negative, non-finite, non-numeric or > 1e7 gains raise ParameterError."""
    with pytest.raises(ParameterError):
        Gains(**kwargs)


def test_boundary_gains_are_accepted():
    """Zero gains and gains of exactly 1e7 are valid."""
    Gains(kp=0.0, kd=0.0, ki=0.0, kn=0.0)
    Gains(kp=1e7, kd=1e7, ki=1e7, kn=1e7)
    Gains(kp=100, kd=20, ki=0, kn=2)  # integers too


@pytest.mark.parametrize("d, n", [(2, 3), (3, 7), (3, 6)])
@pytest.mark.parametrize("null_learning", [None, (2.0, 1.0)])
def test_fused_batch_form_equals_eq8_and_eq10_computed_separately(null_learning, d, n):
    """control_and_learning_errors equals the literal control_law and learning_error (with J# and N),
    for the planar task (d = 2, the closed form) and a 3-D one (a Panda's 7 joints, a UR5's 6)."""
    from cmp.controller import BatchGains, control_and_learning_errors

    rng = np.random.default_rng(21)
    B = 5
    J = rng.normal(size=(B, d, n))
    e, e_d, e_dd = rng.normal(size=(3, B, d))
    dq, dv, tau_f = rng.normal(size=(3, B, n))
    gains = BatchGains.stack([Gains(kp=100 + i, kd=20 - i, ki=0.5 * i, kn=0.3 * i, kq=3.0 * i) for i in range(B)])
    tau, e_learn = control_and_learning_errors(J, e, e_d, e_dd, dq, dv, tau_f, gains, 20.0, 10.0, null_learning)
    Jp = pseudo_inverse(J)
    N = null_space_projector(J, Jp)
    expected = control_law(Jp, N, e, e_d, e_dd, dq, dv, tau_f, gains)
    np.testing.assert_allclose(tau, expected, rtol=1e-10, atol=1e-10)
    if null_learning is None:
        want = learning_error(Jp, e, e_d, 20.0, 10.0)
    else:
        want = learning_error(Jp, e, e_d, 20.0, 10.0, N, null_learning[0] * dq / 20.0, null_learning[1] * dv / 10.0)
    np.testing.assert_allclose(e_learn, want, rtol=1e-10, atol=1e-10)
    alone, none = control_and_learning_errors(J, e, e_d, e_dd, dq, dv, tau_f, gains, 20.0, 10.0, null_learning, False)
    np.testing.assert_array_equal(alone, tau)  # Eq. (8) without Eq. (10): the same torques, bit for bit
    assert none is None
