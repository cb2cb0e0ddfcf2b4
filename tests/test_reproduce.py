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
    "wall",
    "seconds",
}
WALL_KEYS = {"cmp_impulse_Ns", "high_gain_impulse_Ns", "ratio", "cmp_free_rms_error_m", "high_gain_free_rms_error_m"}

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
    assert {"mean_rms_error_m", "std_rms_error_m", "max_error_m"} <= rows[0].keys()
    assert m["inertia_bump_iteration"] == 9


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


def test_quick_reproduction_wall_favours_the_cmp_at_equal_tracking(quick):
    """High gain tracks at least as well in free space yet hits the wall with far more impulse."""
    _, m = quick
    w = m["wall"]
    assert w["high_gain_free_rms_error_m"] <= w["cmp_free_rms_error_m"]
    assert w["ratio"] >= 10
    assert np.isclose(w["ratio"], w["high_gain_impulse_Ns"] / w["cmp_impulse_Ns"])


def test_quick_reproduction_writes_nonblank_figures(quick):
    """fig1-3.png exist and are not blank images."""
    import matplotlib.image as mpimg

    out, _ = quick
    for name in ("fig1.png", "fig2.png", "fig3.png"):
        img = mpimg.imread(out / name)
        assert img.shape[0] > 300 and img.shape[1] > 500
        assert img[..., :3].std() > 0.05
