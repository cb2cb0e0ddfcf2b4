"""Torque primitives, Eq. (9), and their learning error, Eq. (10)."""

import numpy as np
import pytest

from cmp.errors import ParameterError
from cmp.kernels import VonMisesBasis, weighted_sum
from cmp.reference_forms import learning_error, pseudo_inverse
from cmp.regression import RecursiveRegression, RegressionParams
from cmp.torque_primitive import TorquePrimitive, TPParams, q_filter

RNG = np.random.default_rng(11)
# Eqs. (5)-(6) with the lead and without the Q-filter, whose own tests are below
PARAMS = TPParams(
    basis=VonMisesBasis(20),
    regression=RegressionParams(lam=0.99),
    alpha_t=20.0,
    beta_t=10.0,
    lead=0.08,
    learning_bandwidth=None,
    leakage=0.0,
)
OMEGA = np.pi  # a 2 s period
PHI = OMEGA * 0.01 * np.arange(200)


def test_learning_error_known_answer():
    """Eq. (10) with J = [I 0]: e = J^T (alpha e_y + beta e_y') = (21, 42, 0) for the numbers below."""
    J = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    out = learning_error(pseudo_inverse(J), np.array([1.0, 2.0]), np.array([0.1, 0.2]), 20.0, 10.0)
    np.testing.assert_allclose(out, [21.0, 42.0, 0.0], atol=1e-12)


def test_learning_error_equals_pseudo_inverse_times_weighted_error_batched():
    """Eq. (10) over a batch of samples equals J#_k (alpha e_k + beta e'_k) for each sample k."""
    Jp = np.stack([pseudo_inverse(RNG.normal(size=(2, 3))) for _ in range(5)])
    e, e_d = RNG.normal(size=(5, 2)), RNG.normal(size=(5, 2))
    out = learning_error(Jp, e, e_d, 3.0, 0.5)
    assert out.shape == (5, 3)
    for k in range(5):
        np.testing.assert_allclose(out[k], Jp[k] @ (3.0 * e[k] + 0.5 * e_d[k]), rtol=1e-12)


def test_learning_error_is_zero_for_perfect_tracking():
    """No position and velocity error gives no learning signal."""
    Jp = pseudo_inverse(RNG.normal(size=(2, 3)))
    np.testing.assert_array_equal(learning_error(Jp, np.zeros(2), np.zeros(2), 20.0, 10.0), 0.0)


def test_torque_equals_the_normalised_weighted_kernel_sum():
    """Eq. (9): tau_f(phi) = weighted_sum(psi(phi), w) for every joint."""
    tp = TorquePrimitive(3, PARAMS)
    w = RNG.normal(size=(20, 3))
    tp.set_state(w, np.ones(20))
    np.testing.assert_allclose(tp.torque(PHI), weighted_sum(PARAMS.basis.activations(PHI), w), rtol=1e-13)
    assert tp.torque(0.4).shape == (3,)
    np.testing.assert_allclose(tp.torque(PHI + 2 * np.pi), tp.torque(PHI), atol=1e-9)


def test_fresh_torque_primitive_is_zero():
    """The initial TP is zero (w0 = 0), Sec. 3: 'the initial torque primitives are zero'."""
    tp = TorquePrimitive(3, PARAMS)
    assert tp.w.shape == (20, 3) and tp.P.shape == (20,)
    np.testing.assert_array_equal(tp.torque(PHI), 0.0)


def test_learn_with_zero_error_leaves_the_weights_unchanged():
    """e = 0 everywhere: w stays as it was (only P evolves)."""
    tp = TorquePrimitive(3, PARAMS)
    w = RNG.normal(size=(20, 3))
    tp.set_state(w, np.ones(20))
    tp.learn(PHI, np.zeros((PHI.size, 3)), OMEGA)
    np.testing.assert_array_equal(tp.w, w)


def test_constant_error_moves_every_weight_in_its_direction():
    """A constant error e moves each kernel's weight vector along +e (a positive multiple of e)."""
    tp = TorquePrimitive(3, PARAMS)
    e = np.array([0.5, -1.0, 2.0])
    tp.learn(PHI, np.tile(e, (PHI.size, 1)), OMEGA)
    dw = tp.w
    coeff = dw @ e / (e @ e)
    assert np.all(coeff > 0.0)
    np.testing.assert_allclose(dw, coeff[:, None] * e, atol=1e-12)
    # and the torque itself moves along +e at every phase
    tau = tp.torque(PHI)
    np.testing.assert_allclose(np.cross(tau, e), 0.0, atol=1e-12)
    assert np.all(tau @ e > 0.0)


def test_learn_feeds_the_regression_at_the_lagged_phase():
    """learn(phi, e) equals update_many with kernel activations at phi - Omega lead (the documented lead)."""
    tp = TorquePrimitive(3, PARAMS)
    e = RNG.normal(size=(PHI.size, 3))
    tp.learn(PHI, e, OMEGA)
    reg = RecursiveRegression(20, 3, PARAMS.regression)
    reg.update_many(PARAMS.basis.activations(PHI - OMEGA * PARAMS.lead), e)
    np.testing.assert_allclose(tp.w, reg.w, rtol=1e-12)
    np.testing.assert_allclose(tp.P, reg.P, rtol=1e-12)


def test_zero_lead_is_the_papers_update_law():
    """lead = 0: the error at phase phi updates the kernels active at phi (Eqs. 5-6 as printed)."""
    params = TPParams(basis=VonMisesBasis(20), lead=0.0, learning_bandwidth=None, leakage=0.0)
    tp = TorquePrimitive(2, params)
    e = RNG.normal(size=(PHI.size, 2))
    tp.learn(PHI, e, OMEGA)
    reg = RecursiveRegression(20, 2, params.regression)
    for psi, ek in zip(params.basis.activations(PHI), e):
        reg.update(psi, ek)
    np.testing.assert_allclose(tp.w, reg.w, rtol=1e-10, atol=1e-13)


def test_set_state_loads_copies():
    """set_state stores the given w and P; later changes to the caller's arrays do not leak in."""
    tp = TorquePrimitive(3, PARAMS)
    w, P = RNG.normal(size=(20, 3)), np.full(20, 0.5)
    tp.set_state(w, P)
    w_before = w.copy()
    w[0, 0] += 100.0
    P[0] = 9.0
    np.testing.assert_array_equal(tp.w, w_before)
    assert tp.P[0] == 0.5


@pytest.mark.parametrize(
    "w, P",
    [
        (np.zeros((19, 3)), np.ones(20)),
        (np.zeros((20, 2)), np.ones(20)),
        (np.zeros((20, 3)), np.ones(21)),
        (np.zeros((20, 3)), np.ones((20, 1))),
        (np.full((20, 3), np.nan), np.ones(20)),
        (np.zeros((20, 3)), np.zeros(20)),
        (np.zeros((20, 3)), -np.ones(20)),
        (np.zeros((20, 3)), np.full(20, np.inf)),
    ],
)
def test_set_state_rejects_bad_shapes_and_values(w, P):
    """Wrong shapes, non-finite weights or non-positive covariances raise ParameterError and change nothing."""
    tp = TorquePrimitive(3, PARAMS)
    with pytest.raises(ParameterError):
        tp.set_state(w, P)
    np.testing.assert_array_equal(tp.w, 0.0)
    np.testing.assert_array_equal(tp.P, PARAMS.regression.P0)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"alpha_t": -1.0},
        {"beta_t": float("nan")},
        {"alpha_t": 1e5},
        {"lead": -0.01},
        {"lead": 1.5},
        {"lead": float("inf")},
        {"learning_bandwidth": 0.0},
        {"learning_bandwidth": float("nan")},
        {"leakage": -1e-3},
        {"leakage": 0.5},
        {"dc_leakage": -1e-3},
        {"dc_leakage": float("inf")},
    ],
)
def test_invalid_tp_parameters_raise_parameter_error(kwargs):
    """Negative, non-finite or too large learning gains, or a lead outside [0, 1] s, raise ParameterError."""
    with pytest.raises(ParameterError):
        TPParams(**kwargs)


def test_q_filter_keeps_the_harmonics_up_to_the_bandwidth_and_leaks_them():
    """Harmonics 2 (1 Hz) and 15 (7.5 Hz) of a 2 s period: a 5 Hz filter keeps 1 - leakage of one, none of the other."""
    c = VonMisesBasis(50).centers[:, None]
    low, high = np.cos(2 * c) * [1.0, -2.0, 0.5], np.sin(15 * c) * [3.0, 1.0, -1.0]
    out = q_filter(low + high, OMEGA, 5.0, 1e-3)
    np.testing.assert_allclose(out, (1 - 1e-3) * low, atol=1e-12)
    np.testing.assert_array_equal(q_filter(low + high, OMEGA, None, 0.0), low + high)


def test_q_filter_leaks_the_constant_torque_by_dc_leakage_on_top_and_only_with_a_band():
    """Known answer: a constant plus harmonic 2 (1 Hz) with leakage 1e-3 and dc_leakage 1e-2 keeps
    0.999 of the harmonic and 0.999 * 0.99 of the constant; without a band dc_leakage is ignored."""
    c = VonMisesBasis(50).centers[:, None]
    const, low = np.array([[2.0, -1.0, 0.5]]) + 0 * c, np.cos(2 * c) * [1.0, -2.0, 0.5]
    out = q_filter(const + low, OMEGA, 5.0, 1e-3, 1e-2)
    np.testing.assert_allclose(out, 0.999 * 0.99 * const + 0.999 * low, atol=1e-12)
    np.testing.assert_array_equal(q_filter(const + low, OMEGA, None, 0.0, 1e-2), const + low)


def test_learn_applies_the_q_filter_after_the_regression():
    """With the default Q-filter, learn() equals Eqs. (5)-(6) followed by q_filter of the weights."""
    params = TPParams(basis=VonMisesBasis(50))
    tp = TorquePrimitive(3, params)
    w0 = RNG.normal(size=(50, 3))
    tp.set_state(w0, np.ones(50))
    e = RNG.normal(size=(PHI.size, 3))
    tp.learn(PHI, e, OMEGA)
    reg = RecursiveRegression(50, 3, params.regression)
    reg.w = w0.copy()
    reg.update_many(params.basis.activations(PHI - OMEGA * params.lead), e)
    expected = q_filter(reg.w, OMEGA, params.learning_bandwidth, params.leakage, params.dc_leakage)
    np.testing.assert_allclose(tp.w, expected, rtol=1e-12, atol=1e-12)
    spectrum = np.abs(np.fft.rfft(tp.w, axis=0))
    assert np.all(spectrum[11:] < 1e-12) and np.all(spectrum[1:11].max(axis=0) > 0.1)  # 11/2 Hz > 5 Hz


def test_paper_learning_gains_are_the_defaults():
    """Sec. 3: alpha_t = 20 and beta_t = 10."""
    p = TPParams()
    assert (p.alpha_t, p.beta_t) == (20.0, 10.0)


def test_secant_gain_finds_the_gain_that_cancels_a_linear_response():
    """If the error shrinks by a factor (1 - c*gain), the secant step is 1/c; the new gain is the geometric mean."""
    from cmp.torque_primitive import secant_gain

    rng = np.random.default_rng(3)
    e_prev = rng.normal(size=(50, 3))
    gain, c = 1.0, 0.25  # the update removed only a quarter of the error: the ideal gain is 4
    e = e_prev * (1 - c * gain)
    assert secant_gain(gain, e_prev, e) == pytest.approx(np.sqrt(gain * 4.0))


def test_secant_gain_shrinks_after_an_overshoot_and_respects_its_bounds():
    """An update that overshot (error flipped sign) lowers the gain, never below the lower bound."""
    from cmp.torque_primitive import secant_gain

    e_prev = np.ones((20, 3))
    overshoot = secant_gain(2.0, e_prev, -0.8 * e_prev)
    assert overshoot < 2.0
    assert secant_gain(1.0, e_prev, 1.5 * e_prev, bounds=(0.2, 10.0)) == pytest.approx(np.sqrt(0.2))


def test_secant_gain_restarts_at_one_when_the_error_jumps():
    """A jump of the error (the dynamics changed) is no guide for the gain: it restarts at 1."""
    from cmp.torque_primitive import secant_gain

    e_prev = np.ones((20, 3))
    assert secant_gain(5.0, e_prev, 3.0 * e_prev) == 1.0
    assert secant_gain(5.0, e_prev, e_prev.copy()) == 5.0


def test_fixed_gain_learning_keeps_the_paper_law(arm, q0):
    """With adaptive_gain=False the learning gain stays at its initial gain, 1 in the paper's law."""
    from cmp.learning import CMPParams, CompliantMovementPrimitive
    from cmp.periodic_dmp import PeriodicDMP
    from cmp.trajectory import reach_and_return

    dmp = PeriodicDMP.fit(reach_and_return([1.0, 1.5], [1.5, 1.5], 2.0, 0.01))
    fixed = CompliantMovementPrimitive(dmp, 3, CMPParams(tp=TPParams(adaptive_gain=False, initial_gain=1.0)))
    adaptive = CompliantMovementPrimitive(dmp, 3)
    for _ in range(4):
        fixed.iterate(arm, q0)
        adaptive.iterate(arm, q0)
    assert fixed.learning_gain == 1.0
    assert adaptive.learning_gain != adaptive.tp.params.initial_gain
