"""The learning law beyond the paper's exact settings: posture, gravity, honest TP figures, the lead
adaptation, long runs, and the paper's literal law for comparison (issue 9's acceptance, on 3 targets)."""

from dataclasses import replace

import numpy as np
import pytest

from cmp.arm import ArmParams
from cmp.experiments import PAPER_LAW, ReachingScenario, run_reaching
from cmp.torque_primitive import TPParams, lead_step


@pytest.fixture(scope="module")
def ours():
    return run_reaching(ReachingScenario(n_targets=3), iterations=25, bump_at=None)


@pytest.fixture(scope="module")
def papers():
    return run_reaching(replace(ReachingScenario(n_targets=3), cmp=PAPER_LAW), iterations=25, bump_at=None)


def test_learning_converges_below_a_millimetre_in_25_iterations(ours):
    """Mean RMS <= 1 mm and worst target <= 3 mm at iteration 25; below 1 cm within 6 iterations."""
    assert ours.mean_rms[24] <= 1e-3 and ours.worst_rms[24] <= 3e-3
    assert ours.iterations_to(0.01) <= 6


def test_the_arm_keeps_its_posture(ours, papers):
    """With the null-space joint path the arm ends each reach within 0.1 rad of where it began; under
    the printed Eq. (8) (null-space damping only) it ends radians away."""
    assert np.nanmax(ours.posture) <= 0.1
    assert np.nanmax(papers.posture) > 1.0


def test_the_tp_approaches_the_inverse_dynamics_of_the_desired_motion(ours, papers):
    """TP vs RNEA(q_d, q_d', q_d'') <= 10 % (median over targets) with our law, far from it with the
    paper's, whose TP cannot hold the null-space share of the torque."""
    assert np.nanmedian(ours.tp_vs_id) <= 0.10
    assert np.nanmedian(papers.tp_vs_id) > 0.2


def test_the_old_figure_measured_only_the_feedback_share(ours):
    """RNEA of the executed motion equals the applied torque, so "TP vs RNEA of the executed motion"
    equals ||tau - tau_f|| / ||tau|| (the feedback share), to 1e-6."""
    np.testing.assert_allclose(ours.tp_vs_rnea, ours.feedback, rtol=1e-6)


def test_gravity_is_learned_as_well():
    """A vertical arm (gravity in the plane): mean <= 1 mm and worst <= 3 mm at iteration 25, posture kept."""
    r = run_reaching(ReachingScenario(n_targets=3, arm=ArmParams(gravity=True)), iterations=25, bump_at=None)
    assert r.mean_rms[24] <= 1e-3 and r.worst_rms[24] <= 3e-3
    assert np.nanmax(r.posture) <= 0.1


@pytest.mark.slow
def test_learning_settles_over_a_long_run():
    """300 iterations without a change: the mean never exceeds 1.2 x its value at iteration 25."""
    r = run_reaching(ReachingScenario(n_targets=3), iterations=300, bump_at=None)
    assert r.mean_rms[25:].max() <= 1.2 * r.mean_rms[24]
    assert not any(d for row in r.diverged for d in row)


def _broadband(K=200, seed=3):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(K, 3))
    X = np.fft.rfft(x, axis=0)
    X[12:] = 0  # smooth, as errors of a learned movement are
    return np.fft.irfft(X, n=K, axis=0)


@pytest.mark.parametrize("offset", [0.04, -0.03, 0.0])
def test_lead_step_moves_the_lead_half_way_to_the_delay(offset):
    """If the error an update removed is e_prev shifted by s (c(s) peaks there), the lead moves by -s / 2."""
    dt, K = 0.01, 200
    e_prev = _broadband(K)
    s = int(round(offset / dt))
    e = e_prev - 0.5 * np.roll(e_prev, -s, axis=0)  # d(t) = 0.5 e_prev(t + s)
    assert lead_step(0.07, e_prev, e, dt, 0.15) == pytest.approx(0.07 - 0.5 * s * dt, abs=2e-3)


def test_lead_step_stays_within_its_bounds_and_ignores_updates_that_removed_nothing():
    """The lead never leaves [0, lead_max]; an update that removed nothing at any shift (the error of a
    slow movement only grew) changes nothing."""
    e_prev = _broadband()
    assert lead_step(0.01, e_prev, e_prev - 0.5 * np.roll(e_prev, -8, axis=0), 0.01, 0.15) == 0.0
    assert lead_step(0.14, e_prev, e_prev - 0.5 * np.roll(e_prev, 8, axis=0), 0.01, 0.15) == 0.15
    slow = np.sin(np.pi * 0.01 * np.arange(200))[:, None] * np.array([1.0, -0.5, 0.2])
    assert lead_step(0.07, slow, 2.0 * slow, 0.01, 0.15) == 0.07


def test_the_lead_adaptation_can_be_switched_off():
    """adaptive_lead=False keeps the initial lead through learning."""
    sc = ReachingScenario(n_targets=1)
    sc = replace(sc, cmp=replace(sc.cmp, tp=TPParams(adaptive_lead=False)))
    from cmp.arm import PlanarArm

    arm = PlanarArm(sc.arm)
    c = sc.primitive(sc.targets()[0], arm.n)
    for _ in range(4):
        c.iterate(arm, sc.initial_configuration(arm))
    assert c.lead == TPParams().lead


@pytest.mark.parametrize("link_mass, bump", [(1.0, 5.0), (2.0, 3.0)])
def test_after_the_change_of_dynamics_learning_is_back_within_10_iterations(link_mass, bump):
    """Rotational inertia x5 at iteration 26 (the paper's change; x3 on 2 kg links): the mean RMS is back
    at or below its value at iteration 25 within 10 iterations (the paper: about 10), and below 1 cm
    within 6 from zero TPs."""
    sc = ReachingScenario(n_targets=3, arm=ArmParams(link_mass=link_mass))
    r = run_reaching(sc, iterations=40, bump_at=26, bump_inertia=bump)
    back = r.readapt_iterations()
    assert back is not None and back <= 10, back
    assert r.iterations_to(0.01) <= 6
    assert r.mean_rms[25] > 10 * r.mean_rms[24]  # the change is felt: the error jumps first
