"""The CMP database and the generalisation's prediction (issue 11's budgets: 10,000 rows inserted in
at most 5 s, a prediction from 200 rows in at most 20 ms).

Insert: 10,000 rows of the paper's CMP (its GET /api/cmp JSON, about 10 kB: DMP and TP weights and
covariances) to targets on a grid, saved as a user's batch saves would be, 100 rows per transaction
(:meth:`CMPDatabase.add_many`: each row's CMP validated by loading it), into a new file in a
temporary folder. Prediction: 200 rows of one task (a 20 x 10 grid of targets around the start,
TPs that vary smoothly with the target), read with :meth:`CMPDatabase.compatible`, turned into
samples, fitted (GP: marginal likelihood, 3 restarts; LWR: leave-one-out bandwidth), then one
:meth:`Generaliser.predict` at a new target. Times are medians (the fit's and the insert's of 3).

    python -m benchmarks.bench_database
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from app.engine.cmp_io import export_cmp
from app.store.cmp_database import CMPDatabase, Learned, Task
from benchmarks.common import machine, median_time, ms, table
from cmp.experiments import ReachingScenario
from cmp.generalisation import Generaliser
from cmp.task_regression import RegressorParams

ROWS, PER_TRANSACTION, FIT_ROWS = 10_000, 100, 200


def grid(n: int, sc: ReachingScenario) -> np.ndarray:
    """n targets on a grid of 0.2-1 m displacements around the start (nx x ny)."""
    nx = int(np.ceil(np.sqrt(2 * n)))
    ny = -(-n // nx)
    xs, ys = np.meshgrid(np.linspace(-1.0, 1.0, nx), np.linspace(-0.5, 0.5, ny))
    return (np.array(sc.y0) + np.c_[xs.ravel(), ys.ravel()])[:n]


def items(n: int, sc: ReachingScenario) -> list[Learned]:
    out = []
    phase = np.linspace(0, 2 * np.pi, 50, endpoint=False)[:, None]
    for t in grid(n, sc):
        c = sc.primitive(t, 3)
        u = t - np.array(sc.y0)
        c.tp.set_state(u[0] * np.sin(phase + u[1]) * np.arange(1, 4), c.tp.P)
        task = Task("planar3", tuple(t), sc.y0, sc.period, gains=sc.cmp.gains)
        out.append(Learned(task, export_cmp(c, 0), iterations=25, final_rms_error_m=5e-4))
    return out


def run() -> list[tuple[str, str, str, str]]:
    sc = ReachingScenario()
    some = items(FIT_ROWS, sc)
    rows_in = [some[i % FIT_ROWS] for i in range(ROWS)]
    inserts = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(3):
            with CMPDatabase(Path(tmp) / f"db{k}.sqlite") as db:
                t0 = time.perf_counter()
                for i in range(0, ROWS, PER_TRANSACTION):
                    db.add_many(rows_in[i : i + PER_TRANSACTION])
                inserts.append(time.perf_counter() - t0)
                size = (Path(tmp) / f"db{k}.sqlite").stat().st_size
        with CMPDatabase(Path(tmp) / "fit.sqlite") as db:
            db.add_many(some)
            read = median_time(lambda: db.stored_cmps(db.compatible("planar3", sc.y0, sc.period)), repeats=5)
            samples = db.stored_cmps(db.compatible("planar3", sc.y0, sc.period))
    query = np.array(sc.y0) + np.array([0.33, 0.21])
    rows = [
        (
            f"insert {ROWS} rows, {PER_TRANSACTION} per transaction",
            f"{np.median(inserts):.2f} s ({size / ROWS / 1e3:.1f} kB a row)",
            "<= 5 s",
            f"{np.median(inserts) / 5:.2f}",
        ),
        (f"read {FIT_ROWS} compatible rows as samples", ms(read), "-", "-"),
    ]
    for method in ("gp", "lwr"):
        params = RegressorParams(method=method)
        fit = median_time(lambda p=params: Generaliser(samples, p), repeats=3, warmup=1)
        g = Generaliser(samples, params)
        predict = median_time(lambda g=g: g.predict(query))
        rows.append(
            (f"{method}: predict from {FIT_ROWS} rows (fit excluded)", ms(predict), "<= 20 ms", f"{predict / 0.02:.2f}")
        )
        rows.append(
            (
                f"{method}: fit + predict from {FIT_ROWS} rows",
                ms(fit + predict),
                "<= 20 ms",
                f"{(fit + predict) / 0.02:.2f}",
            )
        )
    return rows


if __name__ == "__main__":
    print(table(run(), f"CMP database and generalisation on {machine()}"))
