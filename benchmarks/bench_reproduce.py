"""The paper's whole reproduction: batched vs one target at a time vs the naive baseline.

Measures the compute of `cmp-lab reproduce` without figures (8 targets x 40 iterations, the
inertia bump at 26, the inverse-dynamics comparison and both wall tests with their high-gain
tuning: at the CMP's 0.01 s and at 1 kHz), checks
that the batched and the one-at-a-time runs print the same metrics, and times the naive
per-step implementation (benchmarks/naive.py, fixed learning gain, 8 targets x 40 iterations,
no wall test) on the same machine in the same invocation.

On the Panda and the UR5 (with example-robot-data installed) the same reproduction, batched.

    python benchmarks/bench_reproduce.py [--naive-iterations 40]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.common import machine, table
from cmp.experiments import PAPER_LAW, ReachingScenario, run_reaching
from cmp.learning import CMPParams
from cmp.robots import available
from cmp.wall_test import HIGH_GAIN_1KHZ, run_walls


def reproduce(batched: bool, robot: str = "planar3") -> tuple[float, dict]:
    sc = ReachingScenario.on(robot)
    t0 = time.perf_counter()
    r = run_reaching(sc, 40, 26, batched=batched)
    w, w1 = run_walls(sc, tp_weights=r.tp_weights_pre_bump[0], baseline_sims=(None, HIGH_GAIN_1KHZ))
    seconds = time.perf_counter() - t0
    printed = {
        "mean_rms_mm": [f"{x * 1e3:.2f}" for x in r.mean_rms],
        "tp_vs_rnea_pct": f"{np.median(r.tp_vs_rnea) * 100:.1f}",
        "wall_ratio": f"{w.ratio:.1f}",
        "wall_1khz_ratio": f"{w1.ratio:.1f}",
        "readapt": r.readapt_iterations(),
    }
    return seconds, printed


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--naive-iterations", type=int, default=40)
    args = p.parse_args()
    t_batch, m_batch = reproduce(batched=True)
    t_single, m_single = reproduce(batched=False)
    same = m_batch == m_single
    from benchmarks.naive import naive_reaching

    # the naive loop runs Eqs. (5)-(10) as printed: the paper's TP law (Eq. 10's error, no lead, a
    # fixed gain of 1, no Q-filter, lambda 0.995) without a joint path; the library with the same
    tp = PAPER_LAW.tp
    t0 = time.perf_counter()
    naive = naive_reaching(args.naive_iterations, tp=tp)
    t_naive = (time.perf_counter() - t0) * 40 / args.naive_iterations

    sc_fixed = ReachingScenario(cmp=CMPParams(tp=tp, posture=None))
    fixed = run_reaching(sc_fixed, args.naive_iterations, 26)
    agree = float(np.abs(fixed.rms_error - naive).max())
    rows = [
        (
            "full reproduction, batched (goal <= 2 s)",
            f"{t_batch:.2f} s",
            f"{t_naive:.2f} s (naive, reaching only)",
            f"{t_naive / t_batch:.1f}x",
        ),
        (
            "full reproduction, one target at a time",
            f"{t_single:.2f} s",
            f"{t_batch:.2f} s (batched)",
            f"{t_single / t_batch:.2f}x",
        ),
        ("batched and one-at-a-time metrics identical to the printed digits", str(same), "-", "-"),
        (
            "library vs naive RMS errors (printed law, fixed gain and lead), max difference",
            f"{agree * 1e3:.2e} mm",
            "-",
            "-",
        ),
    ]
    for robot in ("panda", "ur5"):
        if available(robot):
            t_robot, _ = reproduce(batched=True, robot=robot)
            rows.append((f"full reproduction on the {robot}, batched (goal <= 10 s)", f"{t_robot:.2f} s", "-", "-"))
    print(table(rows, f"Reproduction compute on {machine()}"))


if __name__ == "__main__":
    main()
