"""Latency of ``POST /api/generalise`` through a real HTTP server, with the model fitted and with a
refit: ``python -m benchmarks.bench_generalise_api [--sizes 8 40 200] [--repeats 50] [--refits 5]``.

The lab (REST only, fast pace, the paper's 8 targets, a database of its own in a temporary folder)
learns 12 iterations; then, for each database size N, one more iteration and ``POST
/api/database/add-learned`` (8 rows) until N rows are stored (the same 8 targets, learned a little
further each time), and:

- *fitted*: ``--repeats`` predictions of the target halfway between the paper's targets 0 and 1,
  the model fitted (the first request after the last fill is left out);
- *refit*: ``--refits`` times a row deleted (``DELETE /api/database/rows/{id}``: the task's rows
  changed), then one prediction, which fits the model again within the request (N-1, N-2, ... rows).

Client-side wall time per request (httpx, keep-alive) and the lab's own ``Server-Timing``; median,
90th percentile and the worst.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from app.background import BackgroundServer
from app.main import create_app
from app.settings import Settings
from benchmarks.common import SCRIPT

MID = [1.0 + math.cos(math.radians(22.5)), 1.5 + math.sin(math.radians(22.5))]  # [m]


def timed(client: httpx.Client) -> tuple[float, float, bool]:
    """One prediction: (client ms, server ms, refit)."""
    t0 = time.perf_counter()
    r = client.post("/api/generalise", json={"target": MID})
    ms = (time.perf_counter() - t0) * 1e3
    r.raise_for_status()
    server = float(r.headers["server-timing"].split("dur=")[1])
    return ms, server, r.json()["uncertainty"]["refit"]


def stats(xs: list[float]) -> str:
    a = np.array(xs)
    return f"median {np.median(a):7.2f}  p90 {np.percentile(a, 90):7.2f}  max {a.max():7.2f}"


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--sizes", type=int, nargs="+", default=[8, 40, 200])
    p.add_argument("--repeats", type=int, default=50)
    p.add_argument("--refits", type=int, default=5)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        settings = Settings(
            viewer=False, realtime=False, pace="fast", database=Path(tmp) / "cmps.sqlite", library=Path(tmp) / "lib"
        )
        with BackgroundServer(create_app(settings)) as url, httpx.Client(base_url=url, headers=SCRIPT, timeout=60) as c:
            for _ in range(11):
                c.post("/api/learning/step").raise_for_status()
            print("rows | fitted: client ms, server ms | refit: client ms, server ms")
            for size in args.sizes:
                while c.get("/api/database").json()["count"] < size:
                    c.post("/api/learning/step").raise_for_status()
                    c.post("/api/database/add-learned").raise_for_status()
                n = c.get("/api/database").json()["count"]
                timed(c)  # waits for the fit after the fill
                fitted = [timed(c) for _ in range(args.repeats)]
                assert not any(r for *_, r in fitted)
                refit = []
                for _ in range(args.refits):
                    last = c.get("/api/database").json()["rows"][-1]["id"]
                    c.delete(f"/api/database/rows/{last}").raise_for_status()
                    refit.append(timed(c))
                    assert refit[-1][2], "a prediction after a delete refits"
                print(
                    f"{n:4d} | fitted  client {stats([x[0] for x in fitted])}  server {stats([x[1] for x in fitted])}"
                )
                print(f"{'':4} | refit   client {stats([x[0] for x in refit])}  server {stats([x[1] for x in refit])}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
