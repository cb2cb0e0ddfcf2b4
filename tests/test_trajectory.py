"""Sampled trajectories: the reach-and-return demonstration and periodic finite differences."""

import numpy as np
import pytest

from cmp.errors import ParameterError
from cmp.trajectory import Trajectory, minimum_jerk, reach_and_return

START, GOAL = np.array([1.0, 1.5]), np.array([1.6, 0.7])


@pytest.fixture(scope="module")
def demo():
    return reach_and_return(START, GOAL, 2.0, 0.01)


def test_reach_and_return_starts_at_start_and_reaches_goal_at_half_period(demo):
    """y(0) = start and y(T/2) = goal."""
    assert demo.n_samples == 200
    np.testing.assert_allclose(demo.y[0], START, atol=1e-15)
    np.testing.assert_allclose(demo.y[100], GOAL, atol=1e-12)
    assert demo.period == pytest.approx(2.0)


def test_reach_and_return_ends_back_at_start(demo):
    """The return half mirrors the reach, y(T - t) = y(t), so the period closes at the start."""
    np.testing.assert_allclose(demo.y[1:][::-1], demo.y[1:], atol=1e-12)
    np.testing.assert_allclose(demo.yd[1:][::-1], -demo.yd[1:], atol=1e-12)
    # the last sample precedes the wrap by one step: minimum jerk leaves it within 10 (dt / (T/2))^3 |goal - start|
    assert np.linalg.norm(demo.y[-1] - START) <= 10 * (0.01 / 1.0) ** 3 * np.linalg.norm(GOAL - START) * 1.001


def test_reach_and_return_has_zero_velocity_and_acceleration_at_turning_points(demo):
    """At t = 0 and t = T/2 the velocity and acceleration vanish (a smooth periodic closure)."""
    for k in (0, 100):
        np.testing.assert_allclose(demo.yd[k], 0.0, atol=1e-12)
        np.testing.assert_allclose(demo.ydd[k], 0.0, atol=1e-12)


def test_reach_and_return_moves_along_the_straight_segment(demo):
    """Every sample lies on the segment from start to goal."""
    d = (GOAL - START) / np.linalg.norm(GOAL - START)
    rel = demo.y - START
    np.testing.assert_allclose(rel[:, 0] * d[1] - rel[:, 1] * d[0], 0.0, atol=1e-12)
    s = rel @ d / np.linalg.norm(GOAL - START)
    assert np.all((s >= -1e-12) & (s <= 1 + 1e-12))


def test_reach_and_return_derivatives_are_consistent_with_positions(demo):
    """yd and ydd agree with central differences of y within the truncation bounds dt^2/6 |y^(3)|, dt^2/12 |y^(4)|."""
    fd = Trajectory.from_periodic_positions(demo.dt, demo.y)
    d, half, dt = np.abs(GOAL - START), 1.0, demo.dt
    jerk_max, snap_max = 60.0 * d / half**3, 360.0 * d / half**4  # max |p^(3)|, |p^(4)| of minimum jerk
    assert np.all(np.abs(fd.yd - demo.yd) <= dt**2 / 6 * jerk_max * 1.01)
    # the jerk jumps sign at the turning points (samples 0 and K/2), where the second difference is only O(dt)
    smooth = np.ones(demo.n_samples, bool)
    smooth[[0, 100]] = False
    assert np.all(np.abs(fd.ydd - demo.ydd)[smooth] <= dt**2 / 12 * snap_max * 1.01)


def test_minimum_jerk_profile_known_values():
    """p(0) = 0, p(1/2) = 1/2, p(1) = 1, with zero first and second derivatives at both ends."""
    p, dp, ddp = minimum_jerk(np.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(p, [0.0, 0.5, 1.0], atol=1e-15)
    np.testing.assert_allclose(dp[[0, 2]], 0.0, atol=1e-15)
    np.testing.assert_allclose(ddp[[0, 2]], 0.0, atol=1e-13)
    assert dp[1] == pytest.approx(1.875)


def test_from_periodic_positions_matches_analytic_derivatives_of_a_sine():
    """For y = A sin(w t) the wrap-around central differences are the analytic derivatives, to O(dt^2)."""
    T, K, A = 2.0, 400, 0.3
    dt, w = T / K, 2 * np.pi / T
    t = np.arange(K) * dt
    traj = Trajectory.from_periodic_positions(dt, A * np.sin(w * t))
    assert traj.y.shape == (K, 1)
    np.testing.assert_allclose(traj.yd[:, 0], A * w * np.cos(w * t), atol=A * w * (w * dt) ** 2 / 6 * 1.01)
    np.testing.assert_allclose(traj.ydd[:, 0], -A * w**2 * np.sin(w * t), atol=A * w**2 * (w * dt) ** 2 / 12 * 1.01)


def test_from_periodic_positions_has_the_exact_discrete_factors_for_a_sine():
    """Central differences of a sine scale it by sin(w dt)/(w dt) and (2 - 2 cos(w dt))/(w dt)^2 exactly."""
    T, K = 1.5, 60
    dt, w = T / K, 2 * np.pi / T
    t = np.arange(K) * dt
    y = np.stack([np.sin(w * t), 2 * np.cos(w * t)], axis=1)
    traj = Trajectory.from_periodic_positions(dt, y)
    yd_true = np.stack([w * np.cos(w * t), -2 * w * np.sin(w * t)], axis=1)
    np.testing.assert_allclose(traj.yd, yd_true * np.sin(w * dt) / (w * dt), atol=1e-12)
    np.testing.assert_allclose(traj.ydd, -(w**2) * y * (2 - 2 * np.cos(w * dt)) / (w * dt) ** 2, atol=1e-10)


def test_trajectory_arrays_are_read_only_copies():
    """A Trajectory copies its inputs and makes them read-only."""
    y = np.zeros((5, 2))
    traj = Trajectory(0.1, y, y, y)
    y[0, 0] = 1.0
    assert traj.y[0, 0] == 0.0
    for a in (traj.y, traj.yd, traj.ydd):
        with pytest.raises(ValueError):
            a[0, 0] = 3.0


def test_time_axis_and_period():
    """t = k dt for k = 0..K-1 and the period is K dt."""
    traj = Trajectory(0.25, np.zeros((8, 1)), np.zeros((8, 1)), np.zeros((8, 1)))
    np.testing.assert_allclose(traj.t, 0.25 * np.arange(8))
    assert traj.period == pytest.approx(2.0)


@pytest.mark.parametrize(
    "dt, y, yd, ydd",
    [
        (0.0, np.zeros((4, 2)), np.zeros((4, 2)), np.zeros((4, 2))),
        (-0.1, np.zeros((4, 2)), np.zeros((4, 2)), np.zeros((4, 2))),
        (float("nan"), np.zeros((4, 2)), np.zeros((4, 2)), np.zeros((4, 2))),
        (0.1, np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 2))),
        (0.1, np.zeros(4), np.zeros(4), np.zeros(4)),
        (0.1, np.zeros((4, 2)), np.zeros((4, 3)), np.zeros((4, 2))),
        (0.1, np.zeros((4, 2)), np.zeros((4, 2)), np.full((4, 2), np.nan)),
    ],
)
def test_invalid_trajectories_raise_parameter_error(dt, y, yd, ydd):
    """A non-positive step, fewer than 2 samples, a wrong rank, mismatched shapes or NaNs raise ParameterError."""
    with pytest.raises(ParameterError):
        Trajectory(dt, y, yd, ydd)


def test_too_short_reach_and_return_raises_parameter_error():
    """A duration of fewer than 4 steps raises ParameterError."""
    with pytest.raises(ParameterError):
        reach_and_return(START, GOAL, 0.03, 0.01)
