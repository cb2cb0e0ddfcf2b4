"""Von Mises basis of Eqs. (3) and (9) and its normalised weighted sum."""

import numpy as np
import pytest

from cmp.errors import CMPError, ParameterError
from cmp.kernels import VonMisesBasis, weighted_sum

PHI = np.linspace(-7.0, 13.0, 501)


@pytest.mark.parametrize("n", [2, 7, 40])
def test_activations_are_periodic_in_two_pi(n):
    """psi_i(phi + 2 pi k) equals psi_i(phi) for integer k."""
    basis = VonMisesBasis(n)
    for k in (-2, 1, 3):
        np.testing.assert_allclose(basis.activations(PHI + 2 * np.pi * k), basis.activations(PHI), atol=1e-12)


@pytest.mark.parametrize("n", [2, 9, 50])
def test_each_kernel_peaks_at_one_at_its_centre(n):
    """psi_i(c_i) = 1 and psi_i < 1 everywhere else on the circle."""
    basis = VonMisesBasis(n)
    psi_at_centres = basis.activations(basis.centers)  # (N, N)
    np.testing.assert_allclose(np.diag(psi_at_centres), 1.0, rtol=0, atol=1e-15)
    psi = basis.activations(PHI)
    assert np.all(psi > 0.0)
    assert np.all(psi <= 1.0)
    for i, c in enumerate(basis.centers):
        off = np.abs(np.angle(np.exp(1j * (PHI - c)))) > 1e-6
        assert np.all(psi[off, i] < 1.0)
    grid = 2 * np.pi * np.arange(40 * n) / (40 * n)  # holds every centre at index 40 i
    np.testing.assert_array_equal(np.argmax(basis.activations(grid), axis=0), 40 * np.arange(n))


@pytest.mark.parametrize("n", [2, 5, 40, 123])
def test_centres_are_equally_spaced_in_zero_two_pi(n):
    """The N centres start at 0, lie in [0, 2 pi) and are 2 pi / N apart, also across the wrap."""
    c = VonMisesBasis(n).centers
    assert c.shape == (n,)
    assert c[0] == 0.0
    assert np.all((c >= 0.0) & (c < 2 * np.pi))
    np.testing.assert_allclose(np.diff(np.concatenate([c, [2 * np.pi]])), 2 * np.pi / n, rtol=1e-12)


def test_activation_matches_the_von_mises_formula():
    """psi_i(phi) = exp(h (cos(phi - c_i) - 1)) with the configured width."""
    basis = VonMisesBasis(12, h=7.5)
    expected = np.exp(7.5 * (np.cos(PHI[:, None] - basis.centers[None, :]) - 1.0))
    np.testing.assert_allclose(basis.activations(PHI), expected, rtol=1e-13)


def test_default_width_is_two_and_a_half_times_n():
    """h = None uses h = 2.5 N; an explicit h is used as given."""
    assert VonMisesBasis(40).width == pytest.approx(100.0)
    assert VonMisesBasis(40, h=3.0).width == 3.0


def test_activations_keep_the_phase_shape():
    """A phase of shape S gives activations of shape S + (N,)."""
    basis = VonMisesBasis(6)
    assert basis.activations(0.3).shape == (6,)
    assert basis.activations(np.zeros((4, 3))).shape == (4, 3, 6)


@pytest.mark.parametrize("n", [2, 10, 50])
def test_normalized_activations_sum_to_one(n):
    """sum_i psi_i / sum_j psi_j = 1 at every phase."""
    np.testing.assert_allclose(VonMisesBasis(n).normalized_activations(PHI).sum(axis=-1), 1.0, atol=1e-12)


def test_weighted_sum_of_constant_weights_is_that_constant():
    """Eqs. (3)/(9): all w_i = c gives f(phi) = c, for one DOF and for D DOFs."""
    psi = VonMisesBasis(30).activations(PHI)
    np.testing.assert_allclose(weighted_sum(psi, np.full(30, -2.5)), -2.5, rtol=1e-12)
    consts = np.array([1.0, 0.0, 7.25])
    out = weighted_sum(psi, np.tile(consts, (30, 1)))
    assert out.shape == (PHI.size, 3)
    np.testing.assert_allclose(out, np.broadcast_to(consts, out.shape), atol=1e-12)


def test_weighted_sum_matches_the_normalised_sum_formula():
    """weighted_sum = sum psi_i w_i / sum psi_i, each DOF independently."""
    rng = np.random.default_rng(0)
    basis = VonMisesBasis(20)
    psi = basis.activations(PHI)
    w = rng.normal(size=(20, 2))
    expected = np.stack([(psi * w[:, d]).sum(axis=1) / psi.sum(axis=1) for d in range(2)], axis=1)
    np.testing.assert_allclose(weighted_sum(psi, w), expected, rtol=1e-12)
    np.testing.assert_allclose(weighted_sum(psi, w[:, 0]), expected[:, 0], rtol=1e-12)


def test_weighted_sum_stays_within_the_weight_range():
    """A normalised kernel sum is a convex combination: min w <= f <= max w."""
    rng = np.random.default_rng(1)
    w = rng.uniform(-3, 5, size=25)
    f = weighted_sum(VonMisesBasis(25).activations(PHI), w)
    assert np.all(f >= w.min() - 1e-12)
    assert np.all(f <= w.max() + 1e-12)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n": 1},
        {"n": 0},
        {"n": 2001},
        {"n": 4.0},
        {"n": "8"},
        {"n": 10, "h": 0.0},
        {"n": 10, "h": -1.0},
        {"n": 10, "h": float("nan")},
        {"n": 10, "h": float("inf")},
    ],
)
def test_invalid_basis_parameters_raise_parameter_error(kwargs):
    """Kernel count outside [2, 2000] or non-integer, or a non-positive/non-finite width, raises ParameterError."""
    with pytest.raises(ParameterError):
        VonMisesBasis(**kwargs)


def test_parameter_error_derives_from_the_library_base_and_value_error():
    """ParameterError is a CMPError and a ValueError."""
    assert issubclass(ParameterError, CMPError)
    assert issubclass(ParameterError, ValueError)
