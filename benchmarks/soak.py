"""Soak: the lab learning in fast pace for a long time with a state file; does anything grow?

    python -m benchmarks.soak [--minutes 30] [--viewer] [--compare-seconds 60]

Starts ``cmp-lab`` (its own process, REST only unless ``--viewer``) with ``--state-file`` in a
temporary folder and presses Start in fast pace. Throughout:

- resident memory (VmRSS of the lab's process) every 10 s; reported: at the first sample after
  iteration 1000 and its largest growth after that (goal <= 30 MB);
- ``GET /api/history?limit=1000`` latency, twice a second, the first page (old iterations:
  summaries) and the latest page (the details window): p50 and p99 as the client sees it (goal
  <= 20 ms) and the lab's own time (``Server-Timing``);
- iterations per second, and the saves' own time (``GET /api/health``: mean and largest).

At the end: a config change (a save that writes config and CMPs too, goal <= 50 ms), the sizes
of the file and of its write-ahead log (which SQLite resets, not shrinks, at checkpoints), then
a SIGKILL at a random moment while learning and a restart on the same file: the iteration the
killed lab last reported vs the one restored (goal: nothing reported is lost).
``--compare-seconds N`` first runs the lab N s without a state file and N s with one, for the
cost of saving after every iteration on fast-pace learning. Prints one table.
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

from benchmarks.common import SCRIPT, machine


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS")


class Lab:
    """One ``cmp-lab`` process on a free port, optionally with a state file."""

    def __init__(self, state: Path | None, viewer: bool = False):
        self.port = _free_port()
        cmd = [sys.executable, "-m", "app.cli", "--port", str(self.port), "--pace", "fast"]
        cmd += ["--viewer-port", str(_free_port())] if viewer else ["--no-viewer"]
        if state is not None:
            cmd += ["--state-file", str(state)]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.client = httpx.Client(base_url=f"http://127.0.0.1:{self.port}", timeout=30, headers=SCRIPT)
        deadline = time.monotonic() + 60
        while True:
            try:
                self.client.get("/api/health")
                return
            except httpx.TransportError:
                if time.monotonic() > deadline or self.proc.poll() is not None:
                    raise SystemExit("the lab did not start") from None
                time.sleep(0.2)

    def iteration(self) -> int:
        return self.client.get("/api/state").json()["iteration"]

    def stop(self) -> None:
        self.client.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(30)


def rate(lab: Lab, seconds: float) -> float:
    """Iterations per second learned over ``seconds`` of fast pace."""
    lab.client.post("/api/learning/start").raise_for_status()
    time.sleep(2)  # warm up
    n0, t0 = lab.iteration(), time.monotonic()
    time.sleep(seconds)
    n1, t1 = lab.iteration(), time.monotonic()
    return (n1 - n0) / (t1 - t0)


def table(rows: list[tuple[str, str, str, str]], title: str) -> str:
    head = ("measure", "value", "goal", "note")
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(4)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return "\n".join([title, fmt.format(*head), *(fmt.format(*r) for r in rows)])


def pct(values: list[float], q: int) -> float:
    """The q-th percentile (inclusive method: within the samples, however few)."""
    return statistics.quantiles(values, n=100, method="inclusive")[q - 1] if len(values) > 1 else values[0]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--minutes", type=float, default=30.0)
    p.add_argument("--viewer", action="store_true", help="run the viewer too (no browser attached)")
    p.add_argument("--compare-seconds", type=float, default=0.0, help="iterations/s without and with a state file")
    p.add_argument("--seed", type=int, default=None, help="of the random kill moment")
    args = p.parse_args()
    rows: list[tuple[str, str, str, str]] = []
    with tempfile.TemporaryDirectory(prefix="cmp-lab-soak-") as tmp:
        if args.compare_seconds:
            for label, state in (("without", None), ("with", Path(tmp) / "compare.sqlite")):
                lab = Lab(state, args.viewer)
                try:
                    r = rate(lab, args.compare_seconds)
                finally:
                    lab.stop()
                rows.append((f"iterations/s {label} a state file", f"{r:.1f}", "", f"{args.compare_seconds:g} s"))
        path = Path(tmp) / "soak.sqlite"
        lab = Lab(path, args.viewer)
        try:
            rows += soak(lab, args.minutes * 60)
            rows += kill_and_restart(lab, path, args.viewer, random.Random(args.seed))
        finally:
            lab.stop()
    print(table(rows, f"Soak: {args.minutes:g} min of fast pace with a state file ({machine()})"))
    return 0


def soak(lab: Lab, seconds: float) -> list[tuple[str, str, str, str]]:
    c = lab.client
    c.post("/api/learning/start").raise_for_status()
    t0 = time.monotonic()
    samples: list[tuple[float, int, float]] = []  # (t, iteration, rss)
    first_page: list[float] = []
    last_page: list[float] = []
    server: list[float] = []  # [s], the lab's own time for those requests (Server-Timing)
    next_rss = t0
    while (now := time.monotonic()) < t0 + seconds:
        if now >= next_rss:
            samples.append((now - t0, lab.iteration(), rss_mb(lab.proc.pid)))
            next_rss += 10
        n = samples[-1][1]
        for since, out in ((0, first_page), (max(0, n - 1000), last_page)):
            s = time.perf_counter()
            r = c.get("/api/history", params={"since": since, "limit": 1000})
            out.append(time.perf_counter() - s)
            r.raise_for_status()
            server.append(float(r.headers["server-timing"].removeprefix("app;dur=")) / 1e3)
            r.json()
        time.sleep(0.5)
    n = lab.iteration()
    elapsed = time.monotonic() - t0
    health = c.get("/api/health").json()["state_file"]
    c.patch("/api/config", json={"gains": {"kp": 130.0}}).raise_for_status()  # config + CMPs + the rest
    full_save = c.get("/api/health").json()["state_file"]["last_save_ms"]
    after = [(t, it, m) for t, it, m in samples if it >= 1000]
    base = after[0] if after else samples[-1]
    growth = max(m for _, _, m in after) - base[2] if after else float("nan")
    db, wal = (p.stat().st_size if p.exists() else 0 for p in (Path(health["path"]), Path(health["path"] + "-wal")))
    fp, lp = first_page, last_page
    return [
        ("iterations", f"{n}", "", f"{n / elapsed:.1f}/s over {elapsed / 60:.1f} min"),
        ("resident memory at iteration >= 1000", f"{base[2]:.0f} MB", "", f"it. {base[1]}, t = {base[0]:.0f} s"),
        ("growth after iteration 1000", f"{growth:.1f} MB", "<= 30 MB", f"{samples[-1][2]:.0f} MB at the end"),
        ("history?limit=1000, first page p50/p99", f"{ms(fp, 50)} / {ms(fp, 99)}", "p99 <= 20 ms", f"{len(fp)} req."),
        ("history?limit=1000, latest page p50/p99", f"{ms(lp, 50)} / {ms(lp, 99)}", "p99 <= 20 ms", f"{len(lp)} req."),
        ("history?limit=1000, in the lab p50/p99", f"{ms(server, 50)} / {ms(server, 99)}", "", "Server-Timing"),
        (
            "save after an iteration, mean / max",
            f"{health['mean_save_ms']:.2f} / {health['max_save_ms']:.1f} ms",
            "",
            f"{health['saves']} saves, on the engine thread",
        ),
        ("save at the end (config, CMPs, learning)", f"{full_save:.2f} ms", "<= 50 ms", ""),
        ("state file / its WAL", f"{db / 1e6:.1f} / {wal / 1e6:.1f} MB", "", f"file: {db / n:.0f} B per iteration"),
    ]


def ms(values: list[float], q: int) -> str:
    return f"{pct(values, q) * 1e3:.1f} ms"


def kill_and_restart(lab: Lab, path: Path, viewer: bool, rng: random.Random) -> list[tuple[str, str, str, str]]:
    """SIGKILL while learning at a random moment, then a restart on the same file."""
    c = lab.client
    c.post("/api/learning/start").raise_for_status()
    time.sleep(rng.uniform(0.5, 3.0))
    reported = lab.iteration()
    time.sleep(rng.uniform(0.0, 0.1))  # a random moment within an iteration or two
    lab.proc.send_signal(signal.SIGKILL)
    lab.proc.wait(30)
    again = Lab(path, viewer)
    try:
        restored = again.iteration()
        status = again.client.get("/api/state").json()["status"]
    finally:
        again.stop()
    lost = "none lost" if reported <= restored else f"{reported - restored} LOST"
    return [
        (
            "SIGKILL: reported / restored iteration",
            f"{reported} / {restored}",
            "none reported lost",
            f"{lost}; {status}",
        )
    ]


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
