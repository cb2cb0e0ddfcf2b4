"""`cmp-lab sweep`: a 16-run sweep on 1 and on 2 local workers (speed-up, parallel efficiency) and
on a local Ray instance against the local pool (the same rows, Ray's overhead).

The sweep is kp = 60, 80, 100, 150 x link_mass = 0.5, 1, 2, 3, each run the whole reproduction
(8 targets x 40 iterations, the bump at 26, both wall tests, as ``cmp-lab reproduce`` does by
default; ``--iterations`` to shorten it, ``--generalisation`` to add that experiment).
Each configuration sweeps into a fresh folder; the rows (but seconds and host) of the three must
be identical. Ray's start-up is timed apart from its sweep. How loaded the machine was: the load
average, and the share of the machine's CPU time that was busy during each sweep (/proc/stat),
beside what the sweep's own runs needed (the sum of their seconds).

    python -m benchmarks.bench_sweep [--iterations 40] [--generalisation] [--no-ray]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from app.cli import build_parser
from app.sweep import run
from app.sweep.experiment import deterministic
from app.sweep.results import JOURNAL, read_journal
from benchmarks.common import machine, table

GRID = ["--param", "kp=60,80,100,150", "--param", "link_mass=0.5,1,2,3"]


def cpu_times() -> tuple[float, float]:
    """(busy, total) jiffies of the whole machine since boot."""
    with open("/proc/stat") as f:
        fields = [float(x) for x in f.readline().split()[1:]]
    idle = fields[3] + fields[4]  # idle + iowait
    return sum(fields) - idle, sum(fields)


def ours() -> float:
    """CPU jiffies of this process and every live descendant (pool workers, Ray's processes and
    workers), with the children they have reaped."""
    stats = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                text = (d / "stat").read_text()
            except OSError:
                continue
            fields = text[text.rindex(")") + 2 :].split()
            stats[int(d.name)] = (int(fields[1]), sum(float(x) for x in fields[11:15]))  # ppid; utime..cstime
    mine, todo = 0.0, [os.getpid()]
    while todo:
        pid = todo.pop()
        mine += stats.get(pid, (0, 0.0))[1]
        todo += [p for p, (ppid, _) in stats.items() if ppid == pid]
    return mine


def sweep(out: Path, *argv: str) -> dict:
    """One sweep into ``out``: its wall time, the machine's busy share meanwhile and the part of it
    that was not ours, its rows."""
    args = build_parser().parse_args(["sweep", "--out", str(out), *GRID, *argv])
    load0, (busy0, total0), ours0 = os.getloadavg()[0], cpu_times(), ours()
    t0 = time.perf_counter()
    assert run(args) == 0
    seconds = time.perf_counter() - t0
    busy1, total1 = cpu_times()
    mine = ours() - ours0  # a local pool's workers are reaped by now: in our children's time
    rows = read_journal(out / JOURNAL)
    assert len(rows) == 16 and all(r["status"] == "ok" for r in rows), [r["status"] for r in rows]
    return {
        "seconds": seconds,
        "busy": (busy1 - busy0) / max(total1 - total0, 1.0),
        "others": (busy1 - busy0 - mine) / max(total1 - total0, 1.0),
        "load": (load0, os.getloadavg()[0]),
        "work": sum(r["seconds"] for r in rows),
        "rows": {r["run_id"]: deterministic(r) for r in rows},
    }


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--iterations", type=int, default=40)
    p.add_argument("--no-ray", action="store_true")
    p.add_argument("--generalisation", action="store_true", help="runs with reproduce's generalisation experiment")
    a = p.parse_args()
    extra = [] if a.iterations == 40 else ["--param", f"iterations={a.iterations}"]
    extra += ["--param", "generalisation=true"] if a.generalisation else []
    print(machine(), f"; load average at the start {os.getloadavg()[0]:.2f}", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        one = sweep(Path(tmp, "one"), *extra, "--workers", "1")
        two = sweep(Path(tmp, "two"), *extra, "--workers", "2")
        ray = ray_start = None
        if not a.no_ray:
            import ray as ray_module

            from app.sweep.threads import THREAD_ENV

            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
            t0 = time.perf_counter()
            ray_module.init(
                num_cpus=2, include_dashboard=False, log_to_driver=False, runtime_env={"env_vars": dict(THREAD_ENV)}
            )
            ray_start = time.perf_counter() - t0
            try:
                ray = sweep(Path(tmp, "ray"), *extra, "--backend", "ray")
            finally:
                ray_module.shutdown()
    speedup = one["seconds"] / two["seconds"]
    rows = [
        ("16 runs, 1 worker", f"{one['seconds']:.1f} s", "", ""),
        ("16 runs, 2 workers", f"{two['seconds']:.1f} s", f"{one['seconds']:.1f} s", f"{speedup:.2f}x"),
        ("parallel efficiency (2 workers)", f"{speedup / 2:.0%}", "", ""),
    ]
    if ray is not None:
        rows += [
            (
                "16 runs, Ray local (2 CPUs)",
                f"{ray['seconds']:.1f} s",
                f"{two['seconds']:.1f} s (pool)",
                f"{ray['seconds'] / two['seconds']:.2f}x",
            ),
            ("Ray start-up (ray.init, once)", f"{ray_start:.1f} s", "", ""),
        ]
    same = one["rows"] == two["rows"] and (ray is None or ray["rows"] == one["rows"])
    compared = "1 worker, 2 workers" + ("" if ray is None else ", Ray")  # what was run
    rows.append((f"rows identical ({compared})", "yes" if same else "NO", "", ""))
    print(table(rows, "cmp-lab sweep, kp x link_mass (4 x 4), the whole reproduction each"))
    print(
        "\nhow loaded the machine was (busy: share of its cores' time during the sweep, all processes; others: "
        "not the sweep's own processes):"
    )
    for name, r in (("1 worker", one), ("2 workers", two), ("Ray", ray)):
        if r is not None:
            print(
                f"  {name:9s}: busy {r['busy']:.0%} (others {r['others']:.0%}), "
                f"load average {r['load'][0]:.2f} -> {r['load'][1]:.2f}, "
                f"the runs' own seconds {r['work']:.1f} s ({r['work'] / 16:.2f} s a run)"
            )
    if not same:
        raise SystemExit("the rows differ between backends")


if __name__ == "__main__":
    main()
