"""``cmp-lab reproduce`` as a user waits for it: the whole process, this tree against an older one.

Both run the default reproduction (the planar arm, 8 targets x 40 iterations, both wall tests, the
three figures) as a fresh ``python -m app.cli reproduce`` with the same interpreter, alternating,
``--runs`` times each, in one invocation (the machine's load drifts; a ratio within one run does
not). The older tree is ``git archive`` of ``--baseline`` (default: the last commit before the
reproduction ran on two cores) unpacked into a temporary folder. It prints the median and best
wall time of each, their CPU time (user + system, the worker included), the ratio of the medians,
and whether both wrote the same metrics.json (every key but ``seconds``).

    python -m benchmarks.bench_whole_reproduce [--baseline REV] [--runs 5] [-- ARGS...]

ARGS go to both reproductions (e.g. ``-- --robot panda``).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import resource
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

from benchmarks.common import machine

ROOT = Path(__file__).resolve().parents[1]
BEFORE = "2c02bcd"  # the last commit before the two-process reproduction


def export(rev: str, into: Path) -> Path:
    """The tree of ``rev`` (its tracked files) unpacked into ``into``."""
    data = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True, capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(into, filter="data")
    return into


def once(tree: Path, out: Path, args: list[str]) -> tuple[float, float, dict]:
    """One whole reproduction in ``tree``: wall seconds, CPU seconds, its metrics (no ``seconds``)."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    cmd = [sys.executable, "-m", "app.cli", "reproduce", "--out", str(out), *args]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=tree, env=env, check=True, capture_output=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    m = json.loads((out / "metrics.json").read_text())
    m.pop("seconds")
    return wall, cpu, m


def imports_from(tree: Path) -> str:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    code = "import app.reproduce, cmp; print(cmp.__file__)"
    done = subprocess.run([sys.executable, "-c", code], cwd=tree, env=env, check=True, capture_output=True, text=True)
    return done.stdout.strip()


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--baseline", default=BEFORE)
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("args", nargs="*")
    a = p.parse_args()
    print(machine())
    with tempfile.TemporaryDirectory() as tmp:
        old = export(a.baseline, Path(tmp) / "old")
        trees = {"this tree": ROOT, f"baseline {a.baseline}": old}
        for name, tree in trees.items():
            where = imports_from(tree)
            assert where.startswith(str(tree)), f"{name} imports cmp from {where}"
        results: dict[str, list[tuple[float, float, dict]]] = {name: [] for name in trees}
        for _ in range(a.runs):
            for name, tree in trees.items():
                results[name].append(once(tree, Path(tmp) / f"out-{len(results[name])}-{name[:4]}", a.args))
    print(f"cmp-lab reproduce {' '.join(a.args)}: whole process, {a.runs} alternating runs each")
    medians = {}
    for name, runs in results.items():
        walls = sorted(w for w, _, _ in runs)
        cpus = sorted(c for _, c, _ in runs)
        medians[name] = walls[len(walls) // 2]
        cpu = cpus[len(cpus) // 2]
        print(f"  {name:22} median {medians[name]:.2f} s, best {walls[0]:.2f} s, CPU median {cpu:.2f} s")
    this, base = medians["this tree"], medians[f"baseline {a.baseline}"]
    print(f"  ratio baseline / this tree: {base / this:.2f}")
    metrics = [m for runs in results.values() for _, _, m in runs]
    same = all(m == metrics[0] for m in metrics)
    print(f"  metrics.json identical across every run of both (but seconds): {same}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
