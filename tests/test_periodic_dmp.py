"""Periodic DMP, Eqs. (2)-(4): target, fit, exact discretisation, convergence and multi-DOF parallelism."""

import numpy as np
import pytest

from cmp.errors import ParameterError
from cmp.kernels import VonMisesBasis
from cmp.periodic_dmp import DMPParams, PeriodicDMP, discretize, dmp_derivatives, forcing_target
from cmp.regression import RegressionParams
from cmp.trajectory import Trajectory, reach_and_return

Y0, TARGET = np.array([1.0, 1.5]), np.array([1.7071, 2.2071])
PARAMS = DMPParams(alpha_z=8.0, beta_z=2.0, basis=VonMisesBasis(50), regression=RegressionParams(lam=0.995), passes=5)


@pytest.fixture(scope="module")
def demo():
    return reach_and_return(Y0, TARGET, 2.0, 0.01)


@pytest.fixture(scope="module")
def dmp(demo):
    return PeriodicDMP.fit(demo, PARAMS)


def test_forcing_target_reproduces_the_demonstrated_acceleration(demo):
    """Eq. (4) inverts Eq. (2): with f = f_t and z = y'/Omega, Eq. (2) gives back y' and y''."""
    omega, g = 2 * np.pi / demo.period, demo.y.mean(axis=0)
    f_t = forcing_target(demo, g, omega, PARAMS)
    z = demo.yd / omega
    zd, yd = dmp_derivatives(demo.y, z, f_t, g, omega, PARAMS)
    np.testing.assert_allclose(yd, demo.yd, atol=1e-12)
    np.testing.assert_allclose(omega * zd, demo.ydd, atol=1e-10)


def test_fitted_dmp_reproduces_the_reach_and_return_demonstration(demo, dmp):
    """A rollout of the DMP learned by recursive regression stays within a few millimetres of the demo."""
    assert dmp.fit_error(demo) < 5e-3
    r = dmp.rollout(demo.dt, demo.n_samples)
    assert np.linalg.norm(r.y - demo.y, axis=1).max() < 1e-2
    assert np.linalg.norm(r.y[100] - TARGET) < 1e-2


def test_fit_sets_frequency_anchor_and_initial_state_from_the_demo(demo, dmp):
    """Omega = 2 pi / T, g = mean position, y0 = first sample and z0 = y'(0) / Omega."""
    assert dmp.omega == pytest.approx(2 * np.pi / demo.period)
    assert dmp.period == pytest.approx(demo.period)
    np.testing.assert_allclose(dmp.g, demo.y.mean(axis=0))
    np.testing.assert_allclose(dmp.y0, demo.y[0])
    np.testing.assert_allclose(dmp.z0, demo.yd[0] / dmp.omega)
    assert dmp.w.shape == (50, 2)


def test_fit_error_decreases_with_more_kernels(demo):
    """More kernels give a finer forcing term and a smaller reproduction error."""
    errors = [PeriodicDMP.fit(demo, DMPParams(basis=VonMisesBasis(n))).fit_error(demo) for n in (8, 20, 60)]
    assert errors[0] > errors[1] > errors[2]


def test_more_regression_passes_do_not_worsen_the_fit(demo):
    """Feeding the demonstration several times refines the recursive fit (1 pass is worse than 5)."""
    one = PeriodicDMP.fit(demo, DMPParams(passes=1)).fit_error(demo)
    five = PeriodicDMP.fit(demo, DMPParams(passes=5)).fit_error(demo)
    assert five < one


def test_discretisation_of_the_homogeneous_part_is_the_critically_damped_exponential():
    """alpha_z = 8, beta_z = 2: exp(A t) = e^(-4 w t) [[1 + 4 w t, w t], [-16 w t, 1 - 4 w t]] (double pole -4 w)."""
    omega, dt = 2.7, 0.013
    Phi, G0, G1 = discretize(omega, dt, PARAMS)
    s = omega * dt
    expected = np.exp(-4 * s) * np.array([[1 + 4 * s, s], [-16 * s, 1 - 4 * s]])
    np.testing.assert_allclose(Phi, expected, rtol=1e-12, atol=1e-15)
    # a constant input u = alpha beta g' drives the state to the equilibrium y = g', z = 0
    g = 0.37
    x = np.zeros(2)
    for _ in range(3000):
        x = Phi @ x + G0 * (8.0 * 2.0 * g)
    np.testing.assert_allclose(x, [g, 0.0], atol=1e-12)


def _rk4(dmp, dt, K, m, forcing_at):
    """Positions at t = k dt of RK4 on Eq. (2) with m substeps per sample; forcing_at(k, s) is f at k dt + s."""
    h = dt / m
    y, z, ys = dmp.y0.copy(), dmp.z0.copy(), [dmp.y0.copy()]

    def rhs(k, s, y, z):
        zd, yd = dmp_derivatives(y, z, forcing_at(k, s), dmp.g, dmp.omega, dmp.params)
        return yd, zd

    for k in range(K - 1):
        for i in range(m):
            s = i * h
            k1 = rhs(k, s, y, z)
            k2 = rhs(k, s + h / 2, y + h / 2 * k1[0], z + h / 2 * k1[1])
            k3 = rhs(k, s + h / 2, y + h / 2 * k2[0], z + h / 2 * k2[1])
            k4 = rhs(k, s + h, y + h * k3[0], z + h * k3[1])
            y = y + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            z = z + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        ys.append(y)
    return np.array(ys)


def test_exact_discretisation_equals_fine_rk4_with_the_same_first_order_hold(dmp):
    """With f linear between samples, the rollout equals a fine RK4 integration of Eq. (2) to round-off."""
    dt, K = 0.01, 120
    f = dmp.forcing(dmp.omega * dt * np.arange(K + 1))
    ref = _rk4(dmp, dt, K, 4, lambda k, s: f[k] + (f[k + 1] - f[k]) * s / dt)
    np.testing.assert_allclose(dmp.rollout(dt, K).y, ref, atol=1e-9)


def test_rollout_agrees_with_fine_rk4_of_the_continuous_forcing(dmp):
    """Against RK4 of Eq. (2) with f(phi(t)) evaluated continuously, the rollout error is second order in dt."""
    errs = []
    for dt, K in ((0.02, 50), (0.01, 100)):  # the same first second
        ref = _rk4(dmp, dt, K, 8, lambda k, s, dt=dt: dmp.forcing(dmp.omega * (k * dt + s)))
        errs.append(np.abs(dmp.rollout(dt, K).y - ref).max())
    amplitude = np.ptp(dmp.rollout(0.01, 200).y, axis=0).max()
    assert errs[1] < 1e-4 * amplitude
    assert errs[0] / errs[1] > 3.0  # halving dt cuts the first-order-hold error about fourfold


def test_zero_weights_converge_to_the_anchor_without_overshoot():
    """f = 0: from y0 < g at rest the critically damped Eq. (2) rises monotonically to g and never passes it."""
    g = np.array([0.5, -1.0])
    y0 = g - np.array([0.8, 0.3])
    dmp = PeriodicDMP(2 * np.pi, g, np.zeros((50, 2)), y0, np.zeros(2), PARAMS)
    r = dmp.rollout(0.01, 600)
    assert np.all(r.y <= g + 1e-12)
    assert np.all(np.diff(r.y, axis=0) >= -1e-12)
    np.testing.assert_allclose(r.y[-1], g, atol=1e-6)
    # known answer of the double pole: y(t) = g + (y0 - g)(1 + 4 w t) e^(-4 w t)
    t = r.t[:, None]
    np.testing.assert_allclose(r.y, g + (y0 - g) * (1 + 8 * np.pi * t) * np.exp(-8 * np.pi * t), atol=1e-10)


def test_multi_dof_dmp_equals_independent_single_dof_dmps(demo):
    """Eq. (2) runs in parallel: a 2-DOF fit and rollout equal two 1-DOF fits and rollouts."""
    joint = PeriodicDMP.fit(demo, PARAMS)
    r = joint.rollout(demo.dt, demo.n_samples)
    for d in range(2):
        one = Trajectory(demo.dt, demo.y[:, [d]], demo.yd[:, [d]], demo.ydd[:, [d]])
        single = PeriodicDMP.fit(one, PARAMS)
        np.testing.assert_allclose(single.w[:, 0], joint.w[:, d], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(single.rollout(demo.dt, demo.n_samples).y[:, 0], r.y[:, d], atol=1e-12)


def test_rollout_velocity_and_acceleration_satisfy_eq2(dmp):
    """The rollout's y' = Omega z and y'' = Omega z' with z' from Eq. (2) at each sample."""
    dt, K = 0.01, 200
    r = dmp.rollout(dt, K)
    fd = Trajectory.from_periodic_positions(dt, r.y)
    inner = slice(2, K - 2)
    assert np.abs(fd.yd[inner] - r.yd[inner]).max() < 2e-3 * np.abs(r.yd).max()
    assert np.abs(fd.ydd[inner] - r.ydd[inner]).max() < 1e-2 * np.abs(r.ydd).max()


def test_forcing_is_the_normalised_kernel_sum(dmp):
    """Eq. (3): f(phi) equals sum psi_i w_i / sum psi_i and is 2 pi periodic."""
    phi = np.linspace(0, 2 * np.pi, 37)
    psi = dmp.params.basis.activations(phi)
    np.testing.assert_allclose(dmp.forcing(phi), psi @ dmp.w / psi.sum(axis=1, keepdims=True), rtol=1e-12)
    np.testing.assert_allclose(dmp.forcing(phi + 2 * np.pi), dmp.forcing(phi), atol=1e-9)


@pytest.mark.parametrize(
    "kwargs",
    [{"alpha_z": 0.0}, {"alpha_z": -8.0}, {"beta_z": 0.0}, {"alpha_z": float("inf")}, {"passes": 0}, {"passes": 1001}],
)
def test_invalid_dmp_parameters_raise_parameter_error(kwargs):
    """Non-positive or infinite gains and a pass count outside [1, 1000] raise ParameterError."""
    with pytest.raises(ParameterError):
        DMPParams(**kwargs)


def test_invalid_dmp_state_raises_parameter_error():
    """A non-positive Omega, wrongly shaped or non-finite w, y0, z0, or a 1-sample rollout raise ParameterError."""
    g, w, y0, z0 = np.zeros(2), np.zeros((50, 2)), np.zeros(2), np.zeros(2)
    for bad in (
        dict(omega=0.0),
        dict(omega=-1.0),
        dict(omega=np.nan),
        dict(w=np.zeros((49, 2))),
        dict(y0=np.zeros(3)),
        dict(z0=np.array([np.nan, 0.0])),
        dict(w=np.full((50, 2), np.inf)),
    ):
        args = dict(omega=1.0, g=g, w=w, y0=y0, z0=z0) | bad
        with pytest.raises(ParameterError):
            PeriodicDMP(params=PARAMS, **args)
    with pytest.raises(ParameterError):
        PeriodicDMP(1.0, g, w, y0, z0, PARAMS).rollout(0.01, 1)


def test_fft_linear_recurrence_equals_the_loop():
    """linear_recurrence (powers of Phi convolved by FFT) equals stepping x <- Phi x + b."""
    from cmp.periodic_dmp import DMPParams, discretize, linear_recurrence

    Phi, _, _ = discretize(np.pi, 0.01, DMPParams())
    rng = np.random.default_rng(4)
    x0, b = rng.normal(size=(2, 3)), rng.normal(size=(257, 2, 3))
    x = [x0]
    for k in range(256):
        x.append(Phi @ x[-1] + b[k])
    np.testing.assert_allclose(linear_recurrence(Phi, x0, b), np.array(x), rtol=0, atol=1e-12)


def test_least_squares_fit_beats_the_recursive_local_fit():
    """The global least-squares fit reproduces a reach-and-return demo far better than the local recursion."""
    from cmp.periodic_dmp import DMPParams, PeriodicDMP
    from cmp.trajectory import reach_and_return

    demo = reach_and_return([1.0, 1.5], [2.0, 1.5], 2.0, 0.01)
    recursive = PeriodicDMP.fit(demo, DMPParams()).fit_error(demo)
    least_squares = PeriodicDMP.fit(demo, DMPParams(method="least_squares")).fit_error(demo)
    assert least_squares < recursive / 10
    assert least_squares < 1e-4
