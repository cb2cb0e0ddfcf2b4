"""Penalty wall contact: a one-sided spring-damper along the wall normal."""

import numpy as np
import pytest

from cmp.contact import Wall, impulse
from cmp.errors import ParameterError

WALL = Wall(point=(1.5, 1.5), normal=(-1.0, 0.0), stiffness=1e4, damping=100.0)


def test_no_force_on_the_free_side():
    """Points with positive signed distance feel no force, whatever their velocity."""
    rng = np.random.default_rng(0)
    p = np.column_stack([rng.uniform(-3.0, 1.4999, 50), rng.uniform(-3, 3, 50)])
    v = rng.normal(scale=5.0, size=(50, 2))
    assert np.all(WALL.signed_distance(p) > 0)
    np.testing.assert_array_equal(WALL.force(p, v), 0.0)


def test_no_force_exactly_at_the_surface():
    """At zero depth there is no force, even moving into the wall."""
    np.testing.assert_array_equal(WALL.force(np.array([1.5, 0.3]), np.array([2.0, 0.0])), 0.0)


def test_penetration_pushes_out_along_the_normal_with_spring_damper_magnitude():
    """At depth d moving with p', F = (k d - c p'.n) n, pointing to the free side."""
    p, v = np.array([1.52, 0.7]), np.array([0.1, 3.0])  # depth 0.02 m, moving in at 0.1 m/s
    F = WALL.force(p, v)
    np.testing.assert_allclose(F, (1e4 * 0.02 + 100.0 * 0.1) * np.array([-1.0, 0.0]), rtol=1e-12)
    assert F @ np.array(WALL.normal) > 0


def test_tangential_velocity_does_not_change_the_force():
    """Only the normal component of the velocity enters the damper (no friction)."""
    p = np.array([1.51, 0.0])
    np.testing.assert_allclose(WALL.force(p, np.array([0.0, 5.0])), WALL.force(p, np.array([0.0, -7.0])), rtol=1e-12)


def test_wall_never_pulls():
    """Leaving the wall fast makes k d - c p'.n negative: the force is clipped to zero, never adhesive."""
    F = WALL.force(np.array([1.501, 0.0]), np.array([-5.0, 0.0]))  # 1e4 * 1e-3 - 100 * 5 < 0
    np.testing.assert_array_equal(F, 0.0)
    rng = np.random.default_rng(1)
    p = np.column_stack([rng.uniform(1.0, 2.0, 200), rng.uniform(-1, 1, 200)])
    F = WALL.force(p, rng.normal(scale=3.0, size=(200, 2)))
    assert np.all(F @ np.array(WALL.normal) >= 0.0)
    n = np.array(WALL.normal)
    np.testing.assert_allclose(F[:, 0] * n[1] - F[:, 1] * n[0], 0.0, atol=1e-12)  # parallel to n


def test_force_batches_over_points():
    """force() maps points (..., 2) and velocities (..., 2) to forces (..., 2)."""
    p = np.zeros((4, 3, 2)) + [1.6, 0.0]
    assert WALL.force(p, np.zeros_like(p)).shape == (4, 3, 2)


def test_signed_distance_known_answer():
    """Distance along the unit normal from the wall point: positive on the free side."""
    wall = Wall(point=(0.0, 1.0), normal=(0.0, 2.0))
    np.testing.assert_allclose(wall.signed_distance(np.array([[5.0, 3.0], [0.0, 0.25]])), [2.0, -0.75])


def test_impulse_of_a_constant_force_is_magnitude_times_duration():
    """sum |F| dt of a constant force F over T = K dt is |F| T."""
    F = np.tile([3.0, -4.0], (250, 1))
    assert impulse(F, 0.004) == pytest.approx(5.0 * 1.0, rel=1e-12)
    assert impulse(np.zeros((10, 2)), 0.01) == 0.0


def test_wall_normal_is_normalised():
    """The stored normal has unit length and the given direction."""
    wall = Wall(normal=(3.0, 4.0))
    assert wall.normal == pytest.approx((0.6, 0.8))
    assert np.hypot(*Wall(normal=(-1e-3, 2e-3)).normal) == pytest.approx(1.0)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"normal": (0.0, 0.0)},
        {"normal": (1.0, 0.0, 0.0)},
        {"point": (np.nan, 0.0)},
        {"point": (1.0,)},
        {"normal": (np.inf, 1.0)},
        {"stiffness": 0.0},
        {"stiffness": -1.0},
        {"stiffness": 1e8},
        {"damping": -1.0},
        {"damping": 1e6},
        {"damping": float("nan")},
    ],
)
def test_invalid_wall_raises_parameter_error(kwargs):
    """A zero or non-2D normal, a bad point, or stiffness/damping out of range raises ParameterError."""
    with pytest.raises(ParameterError):
        Wall(**kwargs)
