"""Recursive regression with forgetting, Eqs. (5)-(7), with the corrected Eq. (6)."""

import warnings

import numpy as np
import pytest

from cmp.errors import ParameterError
from cmp.kernels import VonMisesBasis
from cmp.regression import (
    RecursiveRegression,
    RegressionParams,
    accumulate_errors,
    covariance_sequence,
    covariance_update,
    regression_error,
    weight_update,
)

BASIS = VonMisesBasis(12)
K = 80
PHI = 2 * np.pi * np.arange(K) / K
PSI = BASIS.activations(PHI)  # (K, N)
TARGET = np.stack([np.sin(PHI) + 0.3 * np.cos(3 * PHI), 2.0 - np.cos(2 * PHI)], axis=1)  # (K, 2)


def test_covariance_stays_positive_and_decreases_for_lambda_one():
    """With lambda = 1 every P_i stays positive and never grows; it strictly falls where psi_i > 0."""
    P = np.full(BASIS.n, 1.0)
    for _ in range(20):
        for psi in PSI:
            P_new = covariance_update(P, psi, 1.0)
            assert np.all(P_new > 0.0)
            assert np.all(P_new <= P)
            active = psi > 1e-6
            assert np.all(P_new[active] < P[active])
            P = P_new


def test_covariance_update_adds_the_activation_to_the_information():
    """lambda = 1: 1 / P_new = 1 / P + psi (the recursive least-squares information update)."""
    rng = np.random.default_rng(0)
    P, psi = rng.uniform(0.01, 5.0, 30), rng.uniform(1e-6, 1.0, 30)
    np.testing.assert_allclose(1.0 / covariance_update(P, psi, 1.0), 1.0 / P + psi, rtol=1e-12)


def test_covariance_with_forgetting_stays_positive_and_bounded():
    """lambda < 1 keeps P positive and finite over many periods (it settles instead of vanishing)."""
    P = np.full(BASIS.n, 1.0)
    seq = covariance_sequence(P, np.tile(PSI, (50, 1)), 0.95)
    assert np.all(seq > 0.0)
    assert np.all(np.isfinite(seq))
    np.testing.assert_allclose(seq[-1], seq[-1 - K], rtol=1e-6)  # periodic steady state
    assert np.all(seq[-1] > 1e-3)


def test_printed_eq6_would_turn_the_covariance_negative():
    """The literal misprint P (1 - psi / lambda) / lambda is negative for psi > lambda; the corrected form is not."""
    P, psi, lam = np.array([1.0]), np.array([1.0]), 0.9
    misprint = (P - P**2 / ((lam / psi) * P)) / lam
    assert misprint[0] < 0.0
    assert covariance_update(P, psi, lam)[0] > 0.0


def test_one_pass_with_lambda_one_equals_the_prior_regularised_weighted_mean():
    """lambda = 1, w0 = 0: one pass gives w_i = sum_k psi_ik f_k / (1 / P0 + sum_k psi_ik) per kernel."""
    P0 = 0.7
    reg = RecursiveRegression(BASIS.n, 2, RegressionParams(lam=1.0, P0=P0, w0=0.0))
    for psi, f in zip(PSI, TARGET):
        reg.fit_target(psi, f)
    expected = (PSI.T @ TARGET) / (1.0 / P0 + PSI.sum(axis=0))[:, None]
    np.testing.assert_allclose(reg.w, expected, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(reg.P, 1.0 / (1.0 / P0 + PSI.sum(axis=0)), rtol=1e-10)


def test_one_pass_with_a_nonzero_initial_weight_blends_the_prior():
    """lambda = 1: one pass gives w_i = (w0 / P0 + sum psi f) / (1 / P0 + sum psi)."""
    P0, w0 = 2.0, -1.5
    reg = RecursiveRegression(BASIS.n, 2, RegressionParams(lam=1.0, P0=P0, w0=w0))
    for psi, f in zip(PSI, TARGET):
        reg.fit_target(psi, f)
    expected = (w0 / P0 + PSI.T @ TARGET) / (1.0 / P0 + PSI.sum(axis=0))[:, None]
    np.testing.assert_allclose(reg.w, expected, rtol=1e-10)


def test_many_passes_converge_to_the_batch_weighted_least_squares_fit():
    """lambda = 1: repeated passes converge to w_i = sum psi_i f / sum psi_i, the locally weighted constant fit."""
    batch = (PSI.T @ TARGET) / PSI.sum(axis=0)[:, None]
    reg = RecursiveRegression(BASIS.n, 2, RegressionParams(lam=1.0, P0=1.0))
    gaps = []
    for passes in range(1, 201):
        for psi, f in zip(PSI, TARGET):
            reg.fit_target(psi, f)
        if passes in (1, 10, 200):
            gaps.append(np.abs(reg.w - batch).max())
        if passes in (1, 10, 200):
            # closed form after m passes: m sum(psi f) / (1/P0 + m sum psi)
            s_psi = PSI.sum(axis=0)
            np.testing.assert_allclose(
                reg.w, passes * (PSI.T @ TARGET) / (1.0 + passes * s_psi)[:, None], rtol=1e-9, atol=1e-12
            )
    assert gaps[0] > gaps[1] > gaps[2]
    np.testing.assert_allclose(reg.w, batch, rtol=2e-3, atol=1e-4)


def test_batch_fit_minimises_the_weighted_squared_error():
    """The batch weights are the minimisers of sum_k psi_ik (f_k - w_i)^2 (perturbing them increases it)."""
    batch = (PSI.T @ TARGET) / PSI.sum(axis=0)[:, None]

    def cost(w):
        return np.sum(PSI[:, :, None] * (TARGET[:, None, :] - w[None]) ** 2)

    for delta in (1e-3, -1e-3):
        assert cost(batch + delta) > cost(batch)


def test_update_many_equals_repeated_update():
    """update_many over K samples gives the same w and P as K calls of update."""
    rng = np.random.default_rng(3)
    e = rng.normal(size=(K, 3))
    for lam in (1.0, 0.995, 0.9):
        a = RecursiveRegression(BASIS.n, 3, RegressionParams(lam=lam, P0=1.3, w0=0.2))
        b = RecursiveRegression(BASIS.n, 3, RegressionParams(lam=lam, P0=1.3, w0=0.2))
        for _ in range(2):
            for psi, ek in zip(PSI, e):
                a.update(psi, ek)
            b.update_many(PSI, e)
        np.testing.assert_allclose(b.w, a.w, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(b.P, a.P, rtol=1e-13)


def test_accumulate_errors_equals_sequential_weight_updates():
    """The matrix form of Eq. (5) over K samples equals applying weight_update sample by sample."""
    rng = np.random.default_rng(4)
    e = rng.normal(size=(K, 2))
    P_seq = covariance_sequence(np.ones(BASIS.n), PSI, 0.99)
    w = np.zeros((BASIS.n, 2))
    for psi, P, ek in zip(PSI, P_seq, e):
        w = weight_update(w, psi, P, ek)
    np.testing.assert_allclose(accumulate_errors(PSI, P_seq, e), w, rtol=1e-12, atol=1e-14)


def test_regression_error_is_target_minus_each_weight():
    """Eq. (7): e_i = f_t - w_i for every kernel, shape (N, D)."""
    w = np.arange(6.0).reshape(3, 2)
    np.testing.assert_array_equal(regression_error(np.array([1.0, -1.0]), w), np.array([[1, -2], [-1, -4], [-3, -6.0]]))


def test_update_with_zero_error_changes_only_the_covariance():
    """A zero error leaves w unchanged and still shrinks P."""
    reg = RecursiveRegression(BASIS.n, 2, RegressionParams(lam=1.0, w0=0.4))
    reg.update(PSI[0], np.zeros(2))
    np.testing.assert_array_equal(reg.w, 0.4)
    assert np.all(reg.P <= 1.0)
    assert np.all(reg.P[PSI[0] > 1e-6] < 1.0)


def _fit_passes(lam, targets):
    reg = RecursiveRegression(BASIS.n, 2, RegressionParams(lam=lam))
    for f_seq in targets:
        for psi, f in zip(PSI, f_seq):
            reg.fit_target(psi, f)
    return reg.w


def test_forgetting_tracks_a_changed_target():
    """lambda < 1 forgets a target that changed, lambda = 1 keeps averaging it in (half way after equal passes)."""
    shift = np.array([1.0, -2.0])
    old, new = TARGET, TARGET + shift
    gaps = {}
    for lam in (1.0, 0.995):
        switched = _fit_passes(lam, [old] * 20 + [new] * 20)
        only_new = _fit_passes(lam, [new] * 40)
        gaps[lam] = np.abs(switched - only_new)
    # lambda = 1: the weighted mean over all 40 passes, so the gap is 20 s |shift| / (1/P0 + 40 s), s = sum_k psi_ik
    s = PSI.sum(axis=0)[:, None]
    np.testing.assert_allclose(gaps[1.0], 20 * s * np.abs(shift) / (1.0 + 40 * s), rtol=1e-9)
    assert gaps[0.995].max() < 0.01 * gaps[1.0].max()


@pytest.mark.parametrize(
    "kwargs",
    [
        {"lam": 0.4},
        {"lam": 1.01},
        {"lam": float("nan")},
        {"P0": 0.0},
        {"P0": -1.0},
        {"P0": float("inf")},
        {"w0": float("nan")},
        {"w0": float("inf")},
    ],
)
def test_invalid_regression_parameters_raise_parameter_error(kwargs):
    """lambda outside [0.5, 1], a non-positive or infinite P0 or a non-finite w0 raises ParameterError."""
    with pytest.raises(ParameterError):
        RegressionParams(**kwargs)


def test_initial_state_comes_from_the_parameters():
    """A new regression has w = w0 everywhere and P = P0 for every kernel (Sec. 2: P = 1, w = 0)."""
    reg = RecursiveRegression(7, 3, RegressionParams(P0=2.0, w0=0.5))
    assert reg.w.shape == (7, 3) and reg.P.shape == (7,)
    np.testing.assert_array_equal(reg.w, 0.5)
    np.testing.assert_array_equal(reg.P, 2.0)
    default = RegressionParams()
    assert (default.lam, default.P0, default.w0) == (0.995, 1.0, 0.0)


def test_kernels_whose_activation_underflows_to_zero_update_cleanly():
    """With many kernels (N = 200, allowed) far kernels have psi = 0 exactly; Eq. (6) must give P / lambda for
    them, finite and without a divide-by-zero warning."""
    psi = VonMisesBasis(200).activations(0.0)
    assert np.any(psi == 0.0)  # exp(h (cos - 1)) underflows for h = 500
    P = np.full(200, 1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        P_new = covariance_update(P, psi, 0.99)
    assert np.all(np.isfinite(P_new))
    np.testing.assert_allclose(P_new[psi == 0.0], 1.0 / 0.99, rtol=1e-15)


@pytest.mark.parametrize("lam", [1.0, 0.995, 0.9, 0.5])
def test_closed_form_sweeps_equal_the_sample_by_sample_recursion(lam):
    """fit_targets over several passes gives the same w and P as looping fit_target (Eqs. 5-7)."""
    rng = np.random.default_rng(11)
    psi, f = rng.uniform(0, 1, (400, 12)), rng.normal(size=(400, 2))
    loop = RecursiveRegression(12, 2, RegressionParams(lam=lam))
    closed = RecursiveRegression(12, 2, RegressionParams(lam=lam))
    for _ in range(3):
        for k in range(400):
            loop.fit_target(psi[k], f[k])
    closed.fit_targets(psi, f, passes=3)
    np.testing.assert_allclose(closed.w, loop.w, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(closed.P, loop.P, rtol=1e-10)


@pytest.mark.parametrize("lam", [1.0, 0.99, 0.5])
def test_covariance_sequence_equals_repeated_eq6(lam):
    """The cumulative-sum form of the covariance sequence equals K applications of Eq. (6), even for long K."""
    from cmp.regression import covariance_sequence

    rng = np.random.default_rng(12)
    psi = rng.uniform(0, 1, (3000, 5))
    P, expected = np.full(5, 0.7), []
    for row in psi:
        P = covariance_update(P, row, lam)
        expected.append(P)
    np.testing.assert_allclose(covariance_sequence(np.full(5, 0.7), psi, lam), expected, rtol=1e-10)
