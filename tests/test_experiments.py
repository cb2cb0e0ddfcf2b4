"""The paper's experiments (Sec. 3): reaching with a change of dynamics, and the unforeseen wall."""

import numpy as np
import pytest

from cmp.arm import ArmParams, PlanarArm
from cmp.errors import ParameterError
from cmp.experiments import PAPER_LAW, ReachingScenario, run_reaching
from cmp.learning import CMPParams
from cmp.scenario import default_seed
from cmp.wall_test import run_wall, run_walls, wall_across_path

ITERATIONS, BUMP_AT, N_TARGETS = 10, 5, 2


@pytest.fixture(scope="module")
def reaching():
    calls = []
    result = run_reaching(
        ReachingScenario(n_targets=N_TARGETS),
        iterations=ITERATIONS,
        bump_at=BUMP_AT,
        progress=lambda done, total: calls.append((done, total)),
    )
    return result, calls


@pytest.fixture(scope="module")
def wall_result():
    return run_wall(ReachingScenario(), target=0, iterations=12)


@pytest.fixture(scope="module")
def walls():
    """The 10 ms and the 1 kHz collision tests of one CMP, as ``cmp-lab reproduce`` runs them."""
    return run_walls(ReachingScenario(), target=0, iterations=12)


@pytest.mark.parametrize("n, radius, offset", [(8, 1.0, 0.0), (5, 0.6, 30.0), (1, 0.5, -90.0)])
def test_targets_lie_equally_spaced_on_the_circle(n, radius, offset):
    """Targets are on the circle of the given radius around y0, 2 pi / n apart, the first at the offset angle."""
    sc = ReachingScenario(radius=radius, n_targets=n, angle_offset_deg=offset)
    t = sc.targets()
    assert t.shape == (n, 2)
    rel = t - np.asarray(sc.y0)
    np.testing.assert_allclose(np.linalg.norm(rel, axis=1), radius, rtol=1e-12)
    ang = np.arctan2(rel[:, 1], rel[:, 0])
    assert ang[0] == pytest.approx(np.deg2rad(offset))
    np.testing.assert_allclose(np.angle(np.exp(1j * (np.diff(ang) - 2 * np.pi / n))), 0.0, atol=1e-12)


def test_paper_scenario_first_target_is_to_the_right():
    """The default scenario: 8 targets on a 1 m circle around (1, 1.5) m, the first at (2, 1.5) m."""
    t = ReachingScenario().targets()
    assert t.shape == (8, 2)
    np.testing.assert_allclose(t[0], [2.0, 1.5], atol=1e-12)


def test_out_of_reach_scenario_raises_parameter_error():
    """A target circle leaving the arm's workspace raises ParameterError."""
    with pytest.raises(ParameterError):
        ReachingScenario(radius=2.0)
    with pytest.raises(ParameterError):
        ReachingScenario(arm=ArmParams(link_length=0.5))


@pytest.mark.parametrize(
    "kwargs",
    [{"radius": 0.0}, {"radius": -1.0}, {"n_targets": 0}, {"n_targets": 65}, {"period": 0.1}, {"period": 100.0}],
)
def test_invalid_scenario_raises_parameter_error(kwargs):
    """Non-positive radius, a target count outside [1, 64] or a period outside [0.2, 60] s raise ParameterError."""
    with pytest.raises(ParameterError):
        ReachingScenario(**kwargs)


def test_initial_configuration_places_the_end_effector_at_y0():
    """q0 from IK puts the end effector at y0, also for another number of links (default seed)."""
    for arm_params in (ArmParams(), ArmParams(n_links=4, link_length=0.8)):
        sc = ReachingScenario(arm=arm_params, radius=0.5)
        arm = PlanarArm(arm_params)
        assert len(sc.q0_seed) == arm_params.n_links
        np.testing.assert_allclose(arm.forward_kinematics(sc.initial_configuration(arm)), sc.y0, atol=1e-9)
    assert len(default_seed(5)) == 5


def test_run_reaching_returns_the_documented_shapes(reaching):
    """Per-iteration errors (iterations, targets), one execution per target for first/pre-bump/last, TP history
    (iterations, K, n), RNEA and TP weights per target."""
    r, calls = reaching
    K, n = 200, 3
    assert r.targets.shape == (N_TARGETS, 2)
    assert r.rms_error.shape == r.max_error.shape == (ITERATIONS, N_TARGETS)
    assert len(r.diverged) == ITERATIONS and all(len(row) == N_TARGETS for row in r.diverged)
    assert all(d is None for row in r.diverged for d in row)
    assert len(r.first) == len(r.pre_bump) == len(r.last) == N_TARGETS
    assert r.tp_history.shape == (ITERATIONS, K, n)
    assert len(r.ideal) == N_TARGETS and all(tau.shape == (K, n) for tau in r.ideal)
    assert r.tp_vs_rnea.shape == (N_TARGETS,)
    assert len(r.tp_weights_pre_bump) == N_TARGETS
    assert r.bump_at == BUMP_AT and r.detail_target == 0
    assert r.mean_rms.shape == (ITERATIONS,)
    assert np.all(r.max_error >= r.rms_error)
    total = N_TARGETS * ITERATIONS
    assert calls[-1] == (total, total) and all(t == total for _, t in calls)
    assert [d for d, _ in calls] == sorted({d for d, _ in calls})  # strictly increasing progress


def test_run_reaching_records_the_executions_it_reports(reaching):
    """first, pre_bump and last are the executions of iterations 1, bump_at - 1 and the last."""
    r, _ = reaching
    for j in range(N_TARGETS):
        assert r.first[j].rms_error == r.rms_error[0, j]
        assert r.pre_bump[j].rms_error == r.rms_error[BUMP_AT - 2, j]
        assert r.last[j].rms_error == r.rms_error[-1, j]
    np.testing.assert_array_equal(r.tp_history[0], 0.0)  # learning starts from zero TPs
    np.testing.assert_array_equal(r.first[0].tau_f, 0.0)
    np.testing.assert_allclose(r.pre_bump[0].tau_f, r.tp_history[BUMP_AT - 2])


def test_learning_lowers_the_reaching_error_before_the_bump(reaching):
    """Before the change of dynamics the mean error falls every iteration, to under a third of the first."""
    r, _ = reaching
    pre = r.mean_rms[: BUMP_AT - 1]
    assert np.all(np.diff(pre) < 0)
    assert pre[-1] < pre[0] / 3
    assert np.all(r.rms_error[BUMP_AT - 2] < r.rms_error[0])  # for every target


def test_change_of_dynamics_raises_the_error_and_learning_recovers(reaching):
    """The inertia bump at bump_at raises the mean error; continued learning brings it back down."""
    r, _ = reaching
    m = r.mean_rms
    assert m[BUMP_AT - 1] > m[BUMP_AT - 2]
    assert m[-1] < m[BUMP_AT - 1]


def test_iteration_counts_agree_with_the_mean_error(reaching):
    """iterations_to(level) and readapt_iterations() are the first iterations reaching their levels in mean_rms."""
    r, _ = reaching
    m = r.mean_rms
    for level in (m[0] * 2, m[2], (m[1] + m[2]) / 2, m.min(), m.min() / 2):
        it = r.iterations_to(level)
        hits = [i + 1 for i, x in enumerate(m) if x <= level]
        assert it == (hits[0] if hits else None)
    assert r.iterations_to(m.min() / 2) is None
    level = m[BUMP_AT - 2]
    readapt = r.readapt_iterations()
    after = m[BUMP_AT - 1 :]
    if readapt is None:
        assert np.all(after > level)
    else:
        assert readapt >= 2  # the bump iteration itself is worse
        assert after[readapt - 1] <= level * (1 + 1e-9)
        assert np.all(after[: readapt - 1] > level)


def test_tp_before_the_bump_approaches_the_inverse_dynamics_of_the_desired_motion(reaching):
    """After 4 iterations the TP is already far closer to RNEA(q_d, q_d', q_d'') than the zero TP it
    started from (relative RMS 1), and the feedback supplies a minority of the applied torque."""
    r, _ = reaching
    assert np.all(r.tp_vs_id < 0.5)
    assert np.all(r.feedback < 0.5)
    assert [ideal.shape for ideal in r.ideal] == [ex.tau_f.shape for ex in r.pre_bump]


def test_run_reaching_without_a_bump():
    """bump_at = None: no change of dynamics, no re-adaptation count."""
    r = run_reaching(ReachingScenario(n_targets=1), iterations=2, bump_at=None)
    assert r.bump_at is None and r.readapt_iterations() is None
    assert r.rms_error.shape == (2, 1)
    assert r.rms_error[1, 0] < r.rms_error[0, 0]
    with pytest.raises(ParameterError):
        run_reaching(ReachingScenario(n_targets=1), iterations=0)


def test_wall_across_path_is_perpendicular_at_the_fraction():
    """The wall passes through y0 + fraction (target - y0) with its normal pointing back to y0."""
    y0, target = np.array([1.0, 1.5]), np.array([1.0, 0.5])
    wall = wall_across_path(y0, target, 0.6, stiffness=2e4, damping=50.0)
    np.testing.assert_allclose(wall.point, [1.0, 0.9], atol=1e-12)
    np.testing.assert_allclose(wall.normal, [0.0, 1.0], atol=1e-12)
    assert wall.signed_distance(y0) > 0 > wall.signed_distance(target)
    assert (wall.stiffness, wall.damping) == (2e4, 50.0)


def test_high_gain_baseline_at_the_cmps_control_period_is_the_most_accurate_with_the_gain_margin(wall_result):
    """At 0.01 s no feedback-only controller with a gain margin of 2 tracks like the CMP: the baseline is
    then the most accurate candidate that keeps the margin (every gain x2 still stable) and survives the
    wall, and every more accurate candidate diverges against it. It is far more accurate than the stiffest
    baseline that keeps the CMP's damping ratio, and it hits the wall with more than 10 times the CMP's
    impulse (Fig. 3 right; the paper: about 9.4)."""
    from dataclasses import replace

    from cmp.stability import SampledLoop
    from cmp.wall_test import GAIN_MARGIN, SOFTER, stiffer, stiffest_with_margin

    w = wall_result
    sc = ReachingScenario()
    arm = PlanarArm(sc.arm)
    q0 = sc.initial_configuration(arm)
    assert w.control_period == sc.cmp.sim.dt and w.gain_margin == GAIN_MARGIN
    assert not w.accuracy_matched and w.high_gain_free.rms_error > w.cmp_free.rms_error
    base, g = sc.cmp.gains, w.high_gain_gains
    assert g.kp > base.kp and (g.kn, g.kq) == (base.kn, base.kq)
    cmp_ = sc.primitive(sc.targets()[0], arm.n)
    path = cmp_.joint_path(arm, q0)
    loop = SampledLoop(arm, path.q[::20], 0.01, 10)
    assert loop.radius(g.times(GAIN_MARGIN)) < 1
    assert w.high_gain.diverged is None and w.cmp.diverged is None
    beaten = 0
    for edge in stiffest_with_margin(loop, base, GAIN_MARGIN):
        for f in SOFTER:
            c = replace(edge, kp=max(base.kp, edge.kp * f))
            if cmp_.execute(arm, q0, gains=c, use_tp=False).rms_error < 0.999 * w.high_gain_free.rms_error:
                assert cmp_.execute(arm, q0, w.wall, gains=c, use_tp=False).diverged is not None
                beaten += 1
    assert beaten > 0  # the margin alone would have chosen a stiffer baseline, which the wall breaks
    # the baseline that keeps the damping ratio (Kd with the square root of Kp) stops at Kd's limit
    lo, hi = 1.0, 100.0
    while hi / lo > 1.01:
        mid = float(np.sqrt(lo * hi))
        lo, hi = (mid, hi) if loop.radius(stiffer(base, mid).times(GAIN_MARGIN)) < 1 else (lo, mid)
    same_ratio = cmp_.execute(arm, q0, gains=stiffer(base, lo), use_tp=False)
    assert w.high_gain_free.rms_error < same_ratio.rms_error / 5
    assert w.ratio > 10.0
    assert w.ratio == pytest.approx(w.high_gain.impulse / w.cmp.impulse)
    assert w.cmp_free.impulse == 0.0 and w.high_gain_free.impulse == 0.0


def test_a_light_arm_whose_own_gains_lack_the_margin_gets_the_most_accurate_stable_baseline():
    """With 0.3 kg links even the CMP's Kp lacks a gain margin of 2 at 10 ms on target 0: the baseline then
    keeps stability alone (margin 1, said so), survives the wall and is stiffer than the CMP's gains."""
    sc = ReachingScenario(arm=ArmParams(link_mass=0.3))
    w = run_wall(sc, target=0, iterations=12)
    assert w.gain_margin == 1.0 and not w.accuracy_matched
    assert w.high_gain_gains.kp > sc.cmp.gains.kp and w.high_gain.diverged is None
    assert w.ratio > 10.0


def test_a_damping_with_which_even_the_cmps_stiffness_lacks_the_margin_gives_no_candidate():
    """stiffest_with_margin skips dampings beyond the sampled derivative term's limit and returns, for
    the others, gains at the margin's edge along Kp."""
    from dataclasses import replace

    from cmp.controller import Gains
    from cmp.stability import SampledLoop
    from cmp.wall_test import DAMPINGS, stiffest_with_margin

    sc = ReachingScenario(n_targets=1)
    arm = PlanarArm(sc.arm)
    q0 = sc.initial_configuration(arm)
    loop = SampledLoop(arm, sc.primitive(sc.targets()[0], arm.n).joint_path(arm, q0).q[::20], 0.01, 10)
    found = stiffest_with_margin(loop, Gains(), 2.0)
    kds = [g.kd for g in found]
    assert 0 < len(found) < len(DAMPINGS)  # the stiffest dampings lack the margin at 10 ms
    assert max(kds) < 60.0 and loop.radius(Gains(kd=60.0).times(2.0)) > 1
    for g in found:
        assert loop.radius(g.times(2.0)) < 1 < loop.radius(replace(g, kp=1.02 * g.kp).times(2.0))


@pytest.mark.slow
def test_high_gain_baseline_at_1khz_tracks_at_least_as_well_and_hits_far_harder(wall_result, walls):
    """The second, labelled comparison: at a 1 kHz control loop feedback alone can match the CMP's free-space
    accuracy, and then pushes into the wall with many times the CMP's impulse, and harder than the most
    accurate baseline the 10 ms loop allows."""
    w = walls[1]
    assert w.control_period == 0.001 and w.accuracy_matched and w.gain_margin is None
    assert w.high_gain_free.rms_error <= w.cmp_free.rms_error
    assert w.cmp.impulse == pytest.approx(wall_result.cmp.impulse)
    assert w.ratio > 10 and w.ratio > 2 * wall_result.ratio


def test_wall_tests_run_together_give_each_the_numbers_it_has_alone(wall_result, walls):
    """run_walls, which runs the CMP once for both baselines, gives the 10 ms test exactly what run_wall gives."""
    w = walls[0]
    assert w.control_period == wall_result.control_period == 0.01
    assert w.high_gain_gains == wall_result.high_gain_gains and w.ratio == wall_result.ratio
    for name in ("cmp", "high_gain", "cmp_free", "high_gain_free"):
        a, b = getattr(w, name), getattr(wall_result, name)
        np.testing.assert_array_equal(a.y, b.y)
        np.testing.assert_array_equal(a.force, b.force)
        assert a.impulse == b.impulse


@pytest.mark.parametrize("which", [0, 1])
def test_the_baselines_reported_runs_are_what_its_gains_give_when_run_again(walls, which):
    """The high-gain executions a collision test reports (taken from its gain search where it ran them) equal
    fresh executions of the chosen gains at that control step, in free space and against the wall."""
    from cmp.learning import CMPParams, CompliantMovementPrimitive
    from cmp.wall_test import HIGH_GAIN_1KHZ

    w = walls[which]
    sc = ReachingScenario()
    arm = PlanarArm(sc.arm)
    q0 = sc.initial_configuration(arm)
    sim = HIGH_GAIN_1KHZ if which else sc.cmp.sim
    baseline = CompliantMovementPrimitive(sc.primitive(sc.targets()[0], arm.n).dmp, arm.n, CMPParams(sim=sim))
    for reported, wall in ((w.high_gain_free, None), (w.high_gain, w.wall)):
        again = baseline.execute(arm, q0, wall=wall, gains=w.high_gain_gains, use_tp=False)
        assert reported.diverged is None and again.diverged is None
        np.testing.assert_array_equal(reported.y, again.y)
        np.testing.assert_array_equal(reported.tau, again.tau)
        assert reported.impulse == again.impulse


def test_high_gain_search_never_leaves_the_valid_gains():
    """Whatever the CMP's gains, the baseline's gains are valid Gains (no internal gain surfaces as an
    error), and for gains already near the limit the search stays within it."""
    from cmp.controller import Gains
    from cmp.wall_test import HIGH_GAIN_1KHZ, tune_high_gain

    sc = ReachingScenario(n_targets=1)
    arm = PlanarArm(sc.arm)
    q0 = sc.initial_configuration(arm)
    dmp = sc.primitive(sc.targets()[0], arm.n).dmp
    for base in (Gains(kp=1000.0), Gains(kp=5e6, kd=2e3)):
        for sim in (sc.cmp.sim, HIGH_GAIN_1KHZ):
            gains, _, _, _ = tune_high_gain(
                dmp, arm, q0, 1e-9, base, sim, margin=None if sim is HIGH_GAIN_1KHZ else 2.0
            )
            assert gains.kp <= 1e7 and gains.kd <= 1e7 and gains.kp >= base.kp


def test_bump_at_the_first_iteration_is_refused():
    """bump_at = 1 leaves no iteration before the change to compare with: run_reaching refuses it."""
    with pytest.raises(ParameterError, match="bump_at"):
        run_reaching(ReachingScenario(n_targets=1), iterations=3, bump_at=1)


def test_run_wall_rejects_misshapen_tp_weights():
    """Loaded TP weights of the wrong shape raise the library's ParameterError, not a bare numpy error."""
    with pytest.raises(ParameterError):
        run_wall(ReachingScenario(), tp_weights=np.zeros((7, 3)))


def test_batched_and_one_at_a_time_reaching_give_the_same_numbers():
    """run_reaching(batched=True) and (batched=False) agree on every error and TP."""
    sc = ReachingScenario(n_targets=3)
    a = run_reaching(sc, 4, 3, batched=True)
    b = run_reaching(sc, 4, 3, batched=False)
    np.testing.assert_allclose(a.rms_error, b.rms_error, rtol=1e-12, atol=0)
    np.testing.assert_allclose(a.tp_history, b.tp_history, rtol=0, atol=1e-10)


@pytest.mark.slow
def test_high_gain_tuning_finds_the_narrow_stable_window_of_a_light_arm():
    """For 0.5 kg links the gains accurate enough and still stable span a narrow window; the search finds it,
    and the gains it returns are the softest on its grid: 2 % softer is no longer accurate enough."""
    from cmp.arm import PlanarArm
    from cmp.controller import Gains
    from cmp.wall_test import HIGH_GAIN_1KHZ, stiffer, tune_high_gain

    sc = ReachingScenario(arm=ArmParams(link_mass=0.5))
    arm = PlanarArm(sc.arm)
    q0 = sc.initial_configuration(arm)
    dmp = sc.primitive(sc.targets()[0], arm.n).dmp
    goal = 0.63e-3
    gains, baseline, matched, _ = tune_high_gain(dmp, arm, q0, goal, Gains(), HIGH_GAIN_1KHZ, margin=None)
    ex = baseline.execute(arm, q0, gains=gains, use_tp=False)
    assert matched and ex.diverged is None and ex.rms_error <= goal
    factor = np.sqrt(gains.kp / Gains().kp)
    softer = baseline.execute(arm, q0, gains=stiffer(Gains(), factor / 1.02), use_tp=False)
    assert softer.diverged is not None or softer.rms_error > goal


def test_the_printed_law_agrees_with_a_naive_loop_written_from_the_paper():
    """An independent implementation (benchmarks/naive.py: pinv, one ABA call and one regression
    sample at a time) of Eqs. (8)-(10) as printed, under the paper's TP law, gives the library's
    RMS errors under the same law to rounding, over iterations that learn and the inertia bump."""
    from benchmarks.naive import naive_reaching

    tp = PAPER_LAW.tp
    naive = naive_reaching(3, bump_at=3, n_targets=2, tp=tp)
    library = run_reaching(ReachingScenario(n_targets=2, cmp=CMPParams(tp=tp, posture=None)), 3, 3)
    assert naive[-1].min() != naive[0].min()  # it learned and met the bump
    np.testing.assert_allclose(library.rms_error, naive, rtol=1e-9, atol=1e-12)


def _same(x, y) -> bool:
    """Bit for bit, through the result's fields (arrays, lists, executions)."""
    import dataclasses

    if isinstance(x, np.ndarray):
        return isinstance(y, np.ndarray) and x.shape == y.shape and np.array_equal(x, y, equal_nan=x.dtype.kind == "f")
    if isinstance(x, list):
        return isinstance(y, list) and len(x) == len(y) and all(_same(u, v) for u, v in zip(x, y))
    if dataclasses.is_dataclass(x):
        return all(_same(getattr(x, f.name), getattr(y, f.name)) for f in dataclasses.fields(x))
    return x == y


def test_parts_of_a_run_joined_are_the_whole_run_bit_for_bit():
    from cmp.experiments import ReachingResult

    sc = ReachingScenario(n_targets=3)
    whole = run_reaching(sc, 6, 4)
    parts = [run_reaching(sc, 6, 4, targets=[2]), run_reaching(sc, 6, 4, targets=[0, 1])]
    assert parts[0].tp_history.shape[0] == 0 and parts[1].tp_history.shape[0] == 6  # target 0 is the detail
    joined = ReachingResult.joined(parts)
    assert _same(joined, whole)
    assert np.array_equal(joined.mean_rms, whole.mean_rms)  # the mean over targets sums in the same order


def test_joined_parts_must_hold_every_target_once():
    from cmp.experiments import ReachingResult

    sc = ReachingScenario(n_targets=3)
    a, b = run_reaching(sc, 2, None, targets=[0, 1]), run_reaching(sc, 2, None, targets=[1])
    with pytest.raises(ParameterError, match="every target once"):
        ReachingResult.joined([a, b])


@pytest.mark.parametrize("targets", [[3], [0, 0], [-1], [[0, 1]]])
def test_run_reaching_refuses_targets_that_are_not_distinct_indices(targets):
    with pytest.raises(ParameterError, match="distinct indices"):
        run_reaching(ReachingScenario(n_targets=3), 2, None, targets=targets)
