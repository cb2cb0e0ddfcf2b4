"""Run every benchmark and print its table: ``python -m benchmarks.run_all [--quick]``.

``--quick`` times the naive reproduction baseline on 4 iterations and scales it to 40.
The lab benchmark (viewer rate, REST latency) starts the lab and a headless browser; it is
skipped with ``--no-lab``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--quick", action="store_true")
    p.add_argument("--no-lab", action="store_true")
    args = p.parse_args()
    runs = [
        ["benchmarks.bench_dmp"],
        ["benchmarks.bench_physics"],
        ["benchmarks.bench_database"],
        ["benchmarks.bench_reproduce", "--naive-iterations", "4" if args.quick else "40"],
        ["benchmarks.bench_sweep", *(["--iterations", "10"] if args.quick else [])],
    ]
    if not args.no_lab:
        runs.append(["benchmarks.bench_lab"])
    rc = 0
    for cmd in runs:
        print(f"\n$ python -m {' '.join(cmd)}", flush=True)
        rc |= subprocess.call([sys.executable, "-m", *cmd])
    return rc


if __name__ == "__main__":
    sys.exit(main())
