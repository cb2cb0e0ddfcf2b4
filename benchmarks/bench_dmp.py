"""Periodic DMP learning and rollout against DFKI's movement_primitives (discrete DMP).

What is compared: one reach-and-return demonstration in 2-D (minimum jerk from [1, 1.5] m to
[2, 1.5] m and back, 3 s, 300 samples at 0.01 s). Ours: the periodic DMP (Eqs. 2-4) learned
by the paper's recursive regression (5 sweeps, Eqs. 5-7, in closed form) and by global least
squares, 50 kernels, rolled out on the same 300 samples. Theirs: movement_primitives.dmp.DMP,
a discrete DMP, with 50 weights per dimension (and with its default 10), ``imitate`` then
``open_loop``. Fit error: RMS over samples of |y_dmp - y_demo|. Times are medians.

    python benchmarks/bench_dmp.py
"""

from __future__ import annotations

import numpy as np

from benchmarks.common import machine, median_time, ms, table
from cmp.periodic_dmp import DMPParams, PeriodicDMP
from cmp.trajectory import reach_and_return


def rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def run() -> list[tuple[str, str, str, str]]:
    demo = reach_and_return([1.0, 1.5], [2.0, 1.5], 3.0, 0.01)
    K = demo.n_samples
    rows = []
    ours = {}
    for method in ("recursive", "least_squares"):
        p = DMPParams(method=method)
        dmp = PeriodicDMP.fit(demo, p)
        ours[method] = (
            median_time(lambda p=p: PeriodicDMP.fit(demo, p)),
            median_time(lambda dmp=dmp: dmp.rollout(demo.dt, K)),
            dmp.fit_error(demo),
        )
    try:
        from movement_primitives.dmp import DMP
    except ImportError:  # optional benchmark dependency: pip install -e ".[bench]"
        DMP = None
    theirs = {}
    if DMP is not None:
        T = demo.t
        for n_w in (50, 10):
            mp = DMP(n_dims=2, execution_time=T[-1], dt=demo.dt, n_weights_per_dim=n_w)

            def imitate(mp=mp):
                mp.imitate(T, demo.y)

            imitate()
            mp.configure(start_y=demo.y[0], goal_y=demo.y[-1])
            _, Y = mp.open_loop()
            theirs[n_w] = (median_time(imitate), median_time(mp.open_loop, repeats=10), rms(Y[:K], demo.y))
    base = theirs.get(50)

    def ratio(a: float, b: float | None) -> str:
        return "-" if b is None else f"{b / a:.1f}x"

    for method, (t_fit, t_roll, err) in ours.items():
        rows.append(
            (
                f"learn 300 samples, {method} (goal <= 1 ms)",
                ms(t_fit),
                ms(base[0]) if base else "-",
                ratio(t_fit, base[0] if base else None),
            )
        )
        rows.append(
            (
                f"rollout 300 samples, {method} (goal <= 2 ms)",
                ms(t_roll),
                ms(base[1]) if base else "-",
                ratio(t_roll, base[1] if base else None),
            )
        )
        rows.append(
            (
                f"fit error, {method}",
                f"{err * 1e3:.4f} mm",
                f"{base[2] * 1e3:.4f} mm" if base else "-",
                ratio(err, base[2] if base else None),
            )
        )
    if 10 in theirs:
        rows.append(
            (
                "movement_primitives, 10 weights: learn / rollout / error",
                "-",
                f"{ms(theirs[10][0])} / {ms(theirs[10][1])} / {theirs[10][2] * 1e3:.3f} mm",
                "-",
            )
        )
    return rows


if __name__ == "__main__":
    print(table(run(), f"Periodic DMP vs movement_primitives DMP (50 kernels each) on {machine()}"))
