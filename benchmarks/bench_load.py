"""Load benchmark, run by hand: ``python -m benchmarks.bench_load [--clients 20] [--rate 10] [--browser]``.

20 concurrent REST clients (threads, one keep-alive connection each) poll the state and the
history and send commands (gain changes, start, CMP exports, the odd invalid body that must be a
422) for 60 s while learning runs in fast pace. The lab runs in its own process, as ``cmp-lab``
does (REST on a free port, viewer on with ``--browser``, where one headless Chromium draws it
throughout). Reports requests served, p50/p99 latency per kind and overall, errors (a 5xx, an
unexpected status or a failed connection) and the iterations learned meanwhile.
Goal (issue 5): 0 errors, p99 <= 50 ms, learning still progressing.

Each client polls at ``--rate`` requests per second (default 10: 200 requests/s in all, a
dashboard's or a script's pace) on a fixed schedule, latency counted from the scheduled time.
``--rate 0`` sends back to back: that measures the server's capacity, and its latency is then
just clients / throughput (Little's law), whatever the server does. History polls ask for what
is new (``?since=``, as a dashboard polls); ``--full-history`` reads the first page of the history
(up to 1000 iterations, the default ``limit``) every time, as a careless script would.

The same :func:`run_load` runs, short and small, in ``tests/test_load.py``.
"""

from __future__ import annotations

import argparse
import os
import platform
import random
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import httpx

from benchmarks.common import CHROMIUM, CHROMIUM_FLAGS, SCRIPT, user_chromium

ROOT = Path(__file__).resolve().parent.parent

# kind: (weight, method, path, body or None, expected statuses)
ACTIONS = {
    "state": (40, "GET", "/api/state", None, {200}),
    "history": (25, "GET", "/api/history", None, {200}),
    "config": (12, "PATCH", "/api/config", "gains", {200}),
    "start": (5, "POST", "/api/learning/start", None, {200}),
    "cmp": (8, "GET", "/api/cmp", None, {200}),
    "health": (5, "GET", "/api/health", None, {200}),
    "invalid": (5, "PATCH", "/api/config", "invalid", {422}),
}


@dataclass
class LoadReport:
    duration_s: float
    clients: int
    latencies: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))  # [s] per kind
    errors: list[str] = field(default_factory=list)
    iterations: tuple[int, int] = (0, 0)  # completed iterations at start and end
    statuses: tuple[str, str] = ("", "")
    rate: float = 0.0  # [1/s] per client; 0: back to back
    server: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))  # [s], Server-Timing
    lags: list[float] = field(default_factory=list)  # [s], how late each request left its client

    @property
    def served(self) -> int:
        return sum(len(v) for v in self.latencies.values())

    def percentiles(self, kind: str | None = None, of: str = "latencies") -> tuple[float, float]:
        """p50 and p99 [ms] of one kind (None: all) of the client latencies, or of="server" the
        lab's own time (Server-Timing), or of="lags" the clients' send delays."""
        data = getattr(self, of)
        if isinstance(data, list):
            xs = sorted(data)
        else:
            xs = sorted(data[kind] if kind else [x for v in data.values() for x in v])
        if not xs:
            return float("nan"), float("nan")
        return 1e3 * statistics.median(xs), 1e3 * xs[min(len(xs) - 1, int(0.99 * len(xs)))]

    def lines(self) -> list[str]:
        p50, p99 = self.percentiles()
        late = "; clients sent late by p50 {:.1f} ms, p99 {:.1f} ms".format(*self.percentiles(of="lags"))
        out = [
            f"{self.clients} clients ({f'{self.rate:g} requests/s each' if self.rate else 'back to back'}) "
            f"for {self.duration_s:.1f} s: {self.served} requests served "
            f"({self.served / max(self.duration_s, 1e-9):.0f}/s), {len(self.errors)} errors",
            f"latency p50 {p50:.1f} ms, p99 {p99:.1f} ms (all requests, as the clients saw it)",
            "  of which in the lab (Server-Timing): p50 {:.1f} ms, p99 {:.1f} ms".format(*self.percentiles(of="server"))
            + (late if self.lags else ""),
        ]
        for kind in ACTIONS:
            if self.latencies[kind]:
                a, b = self.percentiles(kind)
                c, d = self.percentiles(kind, of="server")
                out.append(
                    f"  {kind:8s} n={len(self.latencies[kind]):6d}  p50 {a:6.1f} ms  p99 {b:6.1f} ms"
                    f"   in the lab: p50 {c:6.1f} ms  p99 {d:6.1f} ms"
                )
        out.append(
            f"learning: iteration {self.iterations[0]} -> {self.iterations[1]} "
            f"(status {self.statuses[0]} -> {self.statuses[1]})"
        )
        out += [f"  error: {e}" for e in self.errors[:10]]
        return out


def _body(kind: str | None, rng: random.Random):
    if kind == "gains":  # harmless changes around the preset's gains
        return {"gains": {"kd": round(rng.uniform(18.0, 22.0), 2)}}
    if kind == "invalid":
        return rng.choice([{"gains": {"kp": -1}}, {"speed": 1e9}, {"colour": 1}, {"wall": {"point": [0, 0]}}])
    return None


def _client(
    url: str,
    duration: float,
    go: threading.Barrier,
    seed: int,
    report: LoadReport,
    lock: threading.Lock,
    headers: dict,
    rate: float,
    incremental: bool,
) -> None:
    """One client: a request every 1/rate s on a fixed schedule (rate 0: back to back).

    Its connection is opened before all clients pass ``go`` together, so that setting up twenty
    clients is not measured as the server's latency. Latency counts from the scheduled send time,
    so a client held up by a slow reply charges the wait to the requests it delayed (no
    coordinated omission); each client starts at a random phase of its period. ``incremental``:
    history polls ask only for the iterations the client has not seen (``?since=``).
    """
    rng = random.Random(seed)
    kinds = list(ACTIONS)
    weights = [ACTIONS[k][0] for k in kinds]
    local: dict[str, list[float]] = defaultdict(list)
    server: dict[str, list[float]] = defaultdict(list)
    lags: list[float] = []
    errors: list[str] = []
    period = 1.0 / rate if rate > 0 else 0.0
    seen = 0  # iterations of the history this client has read
    with httpx.Client(base_url=url, timeout=30.0, headers=headers) as client:
        client.get("/api/health")  # connect
        go.wait()
        deadline = time.monotonic() + duration
        due = time.perf_counter() + rng.uniform(0.0, period)
        while time.monotonic() < deadline:
            kind = rng.choices(kinds, weights)[0]
            _, method, path, body, expected = ACTIONS[kind]
            wait = due - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            t0 = due if period else time.perf_counter()
            if period:
                lags.append(time.perf_counter() - due)
            due += period
            try:
                params = {"since": seen} if kind == "history" and incremental else None
                r = client.request(method, path, json=_body(body, rng), params=params)
                ok = r.status_code in expected
                if ok and r.status_code == 200:
                    data = r.json()  # a complete, parseable body
                    if kind == "history":
                        seen += len(data["iterations"])
            except (httpx.HTTPError, ValueError) as exc:
                errors.append(f"{kind}: {type(exc).__name__}: {exc}")
                continue
            dt = time.perf_counter() - t0
            if ok:
                local[kind].append(dt)
                timing = r.headers.get("server-timing", "")
                if timing.startswith("app;dur="):
                    server[kind].append(float(timing[8:]) / 1e3)
            else:
                errors.append(f"{kind}: HTTP {r.status_code} {r.text[:200]}")
    with lock:
        for k, v in local.items():
            report.latencies[k].extend(v)
        for k, v in server.items():
            report.server[k].extend(v)
        report.lags.extend(lags)
        report.errors.extend(errors)


def run_load(
    url: str,
    clients: int = 20,
    duration: float = 60.0,
    headers: dict | None = None,
    rate: float = 0.0,
    incremental: bool = False,
) -> LoadReport:
    """Start learning, load the lab from ``clients`` threads for ``duration`` seconds, report.

    ``rate``: requests per second of each client (0: back to back, the server's capacity).
    ``incremental``: history polls read only what is new (else the whole history each time)."""
    headers = {**SCRIPT, **(headers or {})}
    with httpx.Client(base_url=url, timeout=30.0, headers=headers) as c:
        assert c.post("/api/learning/start").status_code == 200
        s0 = c.get("/api/state").json()
    report = LoadReport(duration, clients, rate=rate)
    lock = threading.Lock()
    go = threading.Barrier(clients + 1)
    threads = [
        threading.Thread(
            target=_client,
            args=(url, duration, go, seed, report, lock, headers, rate, incremental),
            daemon=True,
        )
        for seed in range(clients)
    ]
    for t in threads:
        t.start()
    go.wait(60)
    t0 = time.monotonic()
    for t in threads:
        t.join(duration + 60)
    report.duration_s = time.monotonic() - t0
    with httpx.Client(base_url=url, timeout=30.0) as c:
        s1 = c.get("/api/state").json()
    report.iterations, report.statuses = (s0["iteration"], s1["iteration"]), (s0["status"], s1["status"])
    return report


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{platform.system()} {platform.release()}, {os.cpu_count()} cores, {cpu}, Python {platform.python_version()}"
    )


def start_lab(port: int, viewer_port: int | None, engine_nice: int | None = None) -> subprocess.Popen:
    args = [sys.executable, "-m", "app.cli", "--port", str(port), "--pace", "fast"]
    args += [] if engine_nice is None else ["--engine-nice", str(engine_nice)]
    args += ["--viewer-port", str(viewer_port)] if viewer_port else ["--no-viewer"]
    env = {**os.environ, "XDG_DATA_HOME": tempfile.mkdtemp(prefix="cmp-lab-bench-")}  # not the user's library
    return subprocess.Popen(args, cwd=ROOT, env=env, stdout=subprocess.DEVNULL)


def wait_ready(url: str, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if httpx.get(url + "/api/health", timeout=2).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise RuntimeError(f"the lab did not answer at {url}")


def open_browser(url: str, chromium: str):
    """A headless Debian Chromium showing the viewer (see ../shared/BROWSER.md); returns a closer."""
    from playwright.sync_api import sync_playwright

    pw = sync_playwright().start()
    browser = pw.chromium.launch(executable_path=chromium, args=CHROMIUM_FLAGS)
    page = browser.new_page(viewport={"width": 800, "height": 450})
    page.goto(url)
    page.wait_for_function("() => !document.body.innerText.includes('Connecting...')", timeout=30000)

    def close() -> None:
        browser.close()
        pw.stop()

    return close


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clients", type=int, default=20)
    parser.add_argument("--duration", type=float, default=60.0, help="[s]")
    parser.add_argument(
        "--rate", type=float, default=10.0, help="requests per second of each client [1/s]; 0: back to back"
    )
    parser.add_argument(
        "--full-history",
        action="store_true",
        help="every history poll reads the first page of the history (not ?since=)",
    )
    parser.add_argument("--browser", action="store_true", help="viewer on, one headless Chromium connected")
    parser.add_argument("--root-browser", action="store_true", help="let Chromium raise its priority as root")
    parser.add_argument("--engine-nice", type=int, default=None, help="the lab's --engine-nice (default: its own)")
    args = parser.parse_args()
    from app.background import free_port

    port = free_port()
    viewer_port = free_port() if args.browser else None
    lab = start_lab(port, viewer_port, args.engine_nice)
    close = None
    try:
        url = f"http://127.0.0.1:{port}"
        wait_ready(url)
        if viewer_port:
            chromium = CHROMIUM if args.root_browser else user_chromium()  # see user_chromium
            close = open_browser(f"http://127.0.0.1:{viewer_port}", chromium)
        report = run_load(url, args.clients, args.duration, rate=args.rate, incremental=not args.full_history)
    finally:
        if close:
            close()
        lab.terminate()
        lab.wait(30)
    print(f"machine: {machine()}")
    browser = "no" if not viewer_port else "yes, as root" if args.root_browser else "yes, as a user's (user_chromium)"
    print(f"browser connected: {browser}; engine nice: {'default' if args.engine_nice is None else args.engine_nice}")
    print("\n".join(report.lines()))
    progressed = report.iterations[1] > report.iterations[0] and report.statuses[1] == "learning"
    return 0 if not report.errors and progressed else 1


if __name__ == "__main__":
    sys.exit(main())
