"""`cmp-lab reproduce --quick`: the whole pipeline end to end, checked for convergence."""

import json

import numpy as np
import pytest

from app.cli import main

KEYS = {
    "iterations",
    "inertia_bump_iteration",
    "converged_mean_rms_error_m",
    "iterations_to_1cm",
    "readapt_iterations",
    "tp_vs_rnea_relative_rms",
    "tp_vs_id_relative_rms",
    "feedback_share",
    "posture_return_rad",
    "law",
    "wall",
    "wall_1khz",
    "seconds",
}
WALL_KEYS = {
    "control_period_s",
    "cmp_impulse_Ns",
    "high_gain_impulse_Ns",
    "ratio",
    "cmp_free_rms_error_m",
    "high_gain_free_rms_error_m",
    "accuracy_matched",
    "gain_margin",
    "high_gain_kp",
    "high_gain_kd",
}

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro")
    assert main(["reproduce", "--quick", "--out", str(out)]) == 0
    return out, json.loads((out / "metrics.json").read_text())


def test_quick_reproduction_writes_every_metric(quick):
    """metrics.json holds every key the issue names, one row per iteration, in SI units."""
    _, m = quick
    assert KEYS <= m.keys() and WALL_KEYS <= m["wall"].keys()
    rows = m["iterations"]
    assert [r["iteration"] for r in rows] == list(range(1, len(rows) + 1))
    assert {"mean_rms_error_m", "std_rms_error_m", "worst_rms_error_m", "max_error_m"} <= rows[0].keys()
    assert all(r["worst_rms_error_m"] >= r["mean_rms_error_m"] for r in rows)
    assert m["inertia_bump_iteration"] == 9 and m["law"] == "cmp-lab"
    assert m["wall"]["control_period_s"] == 0.01 and m["wall_1khz"]["control_period_s"] == 0.001


def test_quick_reproduction_converges(quick):
    """The learned CMPs track far better than the first execution, and below 1 cm within the run."""
    _, m = quick
    first = m["iterations"][0]["mean_rms_error_m"]
    assert m["converged_mean_rms_error_m"] < first / 20
    assert m["converged_mean_rms_error_m"] < 0.005
    assert m["iterations_to_1cm"] is not None and m["iterations_to_1cm"] <= 8


def test_quick_reproduction_bump_raises_the_error_then_learning_recovers(quick):
    """Inertia x5 raises the error at the bump iteration; the following iterations bring it down."""
    _, m = quick
    means = [r["mean_rms_error_m"] for r in m["iterations"]]
    assert means[8] > 3 * means[7]
    assert means[-1] < means[8] / 3


def test_quick_reproduction_wall_favours_the_cmp(quick):
    """At the CMP's control period the stiffest high gain with the margin tracks worse and still hits the
    wall harder; at 1 kHz, accuracy-matched, it hits far harder."""
    _, m = quick
    w, w1 = m["wall"], m["wall_1khz"]
    assert w["accuracy_matched"] is (w["high_gain_free_rms_error_m"] <= w["cmp_free_rms_error_m"])
    assert w["ratio"] > 1
    assert np.isclose(w["ratio"], w["high_gain_impulse_Ns"] / w["cmp_impulse_Ns"])
    assert w1["accuracy_matched"] and w1["high_gain_free_rms_error_m"] <= w1["cmp_free_rms_error_m"]
    assert w1["ratio"] >= 10


def test_paper_law_and_comparison_of_laws(tmp_path):
    """--law paper records its law and learns worse than ours; --compare-laws writes both and prints a
    column for each; --no-bump records a long-run ratio and no bump."""
    out = tmp_path / "cmp"
    assert main(["reproduce", "--quick", "--no-figures", "--compare-laws", "--out", str(out)]) == 0
    ours = json.loads((out / "metrics.json").read_text())
    paper = json.loads((out / "metrics_paper.json").read_text())
    assert ours["law"] == "cmp-lab" and paper["law"] == "paper"
    assert paper["scenario"]["gains"]["lead_s"] == 0.0 and paper["scenario"]["gains"]["posture_rate"] is None
    assert paper["posture_return_rad"] > 10 * ours["posture_return_rad"]
    out2 = tmp_path / "long"
    args = ["--n-targets", "2", "--no-figures", "--no-bump", "--iterations", "30", "--out", str(out2)]
    assert main(["reproduce", *args]) == 0
    long = json.loads((out2 / "metrics.json").read_text())
    assert long["inertia_bump_iteration"] is None and long["readapt_iterations"] is None
    assert long["long_run"]["ratio_to_iteration_25"] == pytest.approx(
        long["long_run"]["max_mean_after_25_m"] / long["long_run"]["mean_at_25_m"]
    )


def test_quick_reproduction_writes_nonblank_figures(quick):
    """fig1-3.png exist and are not blank images."""
    import matplotlib.image as mpimg

    out, _ = quick
    for name in ("fig1.png", "fig2.png", "fig3.png"):
        img = mpimg.imread(out / name)
        assert img.shape[0] > 300 and img.shape[1] > 500
        assert img[..., :3].std() > 0.05


def test_a_reproduction_on_the_panda_writes_the_same_keys_and_its_robot(tmp_path):
    """`cmp-lab reproduce --robot panda`: metrics.json has every key of the planar run plus the
    robot; the quick run learns, stays in its joint limits, clips no torque, and the wall favours
    the CMP. A payload at the bump and a robot that does not exist are handled."""
    from cmp.robots import available

    if not available("panda"):
        pytest.skip("example-robot-data is not installed")
    out = tmp_path / "panda"
    assert main(["reproduce", "--robot", "panda", "--quick", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert KEYS <= m.keys() and WALL_KEYS <= m["wall"].keys()
    assert m["robot"]["name"] == "panda" and m["robot"]["joints"] == 7 and m["robot"]["task_dim"] == 3
    assert m["scenario"]["gravity"] and m["scenario"]["gravity_compensation"]
    assert len(m["scenario"]["y0_m"]) == 3 and len(m["wall"]["wall_normal"]) == 3
    assert m["converged_mean_rms_error_m"] < 1e-3 and m["torque_clipped_steps"] == 0
    assert m["joint_limit_margin_rad"] > 0.1 and m["wall"]["ratio"] > 1
    assert (out / "fig1.png").stat().st_size > 10_000
    heavy = tmp_path / "payload"
    args = ["--robot", "panda", "--quick", "--no-figures", "--inertia-scale", "1", "--payload-kg", "2"]
    assert main(["reproduce", *args, "--out", str(heavy)]) == 0
    rows = json.loads((heavy / "metrics.json").read_text())["iterations"]
    assert rows[8]["mean_rms_error_m"] > 3 * rows[7]["mean_rms_error_m"]  # the payload at iteration 9 is felt
    with pytest.raises(SystemExit) as exit_info:
        main(["reproduce", "--robot", "kuka", "--quick", "--out", str(tmp_path / "x")])
    assert exit_info.value.code == 2


def test_a_reproduction_whose_wall_cuts_the_arm_says_so_instead_of_a_ratio(tmp_path):
    """The wall across the first reach of a Panda circle turned 40 degrees cuts its links at their
    start: metrics.json has the reason in place of both wall tests, and the run still completes."""
    from cmp.robots import available

    if not available("panda"):
        pytest.skip("example-robot-data is not installed")
    args = ["--robot", "panda", "--quick", "--no-figures", "--radius", "0.15", "--angle-offset-deg", "40"]
    assert main(["reproduce", *args, "--out", str(tmp_path)]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert "cuts the arm at its start posture" in m["wall"]["error"] and "ratio" not in m["wall"]
    assert m["wall_1khz"]["error"] == m["wall"]["error"]
    assert m["converged_mean_rms_error_m"] < 1e-3  # the learning itself is unaffected


@pytest.mark.parametrize("figures", [True, False])
def test_two_processes_give_the_numbers_of_one(tmp_path, figures):
    """The command line as a user runs it (a fresh process, which forks its worker): the reaching
    run in two halves and the figures beside the wall tests, or without figures the 1 kHz wall
    test in the worker, give metrics.json bit for bit."""
    import subprocess
    import sys

    runs = {}
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        cmd = [sys.executable, "-m", "app.cli", "reproduce", "--quick", "--workers", str(workers), "--out", str(out)]
        subprocess.run(cmd + ([] if figures else ["--no-figures"]), check=True, capture_output=True, timeout=300)
        runs[workers] = json.loads((out / "metrics.json").read_text())
        runs[workers].pop("seconds")
        drawn = [(out / f"fig{i}.png") for i in (1, 2, 3)]
        assert all(f.stat().st_size > 10_000 for f in drawn) if figures else not any(f.exists() for f in drawn)
    assert runs[1] == runs[2] and runs[1]["wall_1khz"]["ratio"] > 1


def test_a_bad_worker_count_is_one_line(tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["reproduce", "--quick", "--workers", "0", "--out", str(tmp_path)])
    assert exc.value.code == 2


GENERALISATION_KEYS = {
    "n_database",
    "first_try_mean_rms_error_m",
    "nearest_first_try_mean_rms_error_m",
    "zero_tp_first_try_mean_rms_error_m",
    "improvement_factor",
    "iterations_to_1mm_predicted",
    "iterations_to_1mm_zero",
    "iterations_saved_fraction",
    "first_try_wall_impulse_Ns",
}


@pytest.fixture(scope="module")
def eight(tmp_path_factory):
    """The paper's 8 targets, a short run (the database is their CMPs at iteration 8)."""
    out = tmp_path_factory.mktemp("repro8")
    assert main(["reproduce", "--iterations", "12", "--bump-at", "9", "--generalisation", "--out", str(out)]) == 0
    return out, json.loads((out / "metrics.json").read_text())


def test_the_generalisation_block_has_the_issue_s_keys_and_orders_the_starts(eight):
    """From 8 stored CMPs, the predicted first try beats the nearest stored TP, which beats zero TPs,
    on both held-out sets; learning from the prediction does not throw it away (the mean error does
    not rise with the first update; a target already at its floor may move within the floor's own
    scatter); fig4 is drawn."""
    out, m = eight
    g = m["generalisation"]
    assert GENERALISATION_KEYS <= g.keys() and g["n_database"] == 8 and set(g["sets"]) == {"offset", "inner"}
    for s in g["sets"].values():
        assert s["first_try_mean_rms_error_m"] < s["nearest_first_try_mean_rms_error_m"]
        assert s["nearest_first_try_mean_rms_error_m"] < s["zero_tp_first_try_mean_rms_error_m"]
        curve = s["mean_rms_error_m"]["predicted"]
        assert curve[1] <= curve[0]
    assert g["improvement_factor"] > 5
    assert g["iterations_to_1mm_predicted"] < g["iterations_to_1mm_zero"]
    assert 0.67 < g["wall_impulse_ratio_first_try_to_learned"] < 1.5
    assert (out / "fig4.png").stat().st_size > 10_000


def test_a_database_too_sparse_for_the_held_out_targets_says_so(tmp_path):
    """--quick stores 3 CMPs: the turned targets are too far from them, and the block says why."""
    assert main(["reproduce", "--quick", "--no-figures", "--generalisation", "--out", str(tmp_path)]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert "too far outside the database" in m["generalisation"]["error"]
    assert not (tmp_path / "fig4.png").exists()


def test_the_generalisation_is_asked_for(quick):
    """The paper's reproduction alone by default (issue 12's time): no block, no fig4."""
    out, m = quick
    assert "generalisation" not in m and not (out / "fig4.png").exists()


@pytest.mark.parametrize("low, high", [(0.02, 500.0), (0.42, 0.61)])
def test_log_axes_label_their_ticks_as_plain_numbers(low, high):
    """A log axis of the figures labels its ticks 0.1, 1, 10 (not 10^-1 in mathtext, nor 1e-01),
    and one spanning less than a decade still labels some (its minor ticks)."""
    import matplotlib.pyplot as plt

    from app.reproduce.figures import plain_log_labels

    fig, ax = plt.subplots()
    ax.plot([0, 1], [low, high])
    ax.set_yscale("log")
    plain_log_labels(ax.yaxis)
    fig.canvas.draw()
    labels = [t.get_text() for minor in (False, True) for t in ax.yaxis.get_ticklabels(minor=minor) if t.get_text()]
    plt.close(fig)
    assert labels and all(float(s) > 0 and "$" not in s and "e" not in s for s in labels)
    if high / low > 10:
        assert {"0.1", "1", "10", "100"} <= set(labels)
