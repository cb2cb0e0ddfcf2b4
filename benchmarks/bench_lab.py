"""Lab benchmarks, run by hand: ``python -m benchmarks.bench_lab``.

1. Viewer update rate in live pace with one headless Chromium connected: websocket frames the
   browser receives per second, the server render loop's rate, the page's animation frames per
   second (viser renders on demand, so while the arm moves this is its render rate) and how often
   the end effector's three.js node actually moves in the page. Target: >= 20 Hz.
2. REST latency while learning runs in fast pace: p50/p99 of GET /api/state, GET /api/history
   and PATCH /api/config over real HTTP, the lab in its own process as users run it (viewer on;
   with ``--browser`` also with one headless Chromium drawing the viewer). Target: p99 <= 20 ms.
   PATCH waits for the engine to apply it; in fast pace that happens between two slices of a
   few milliseconds of simulation.

Run from the repository root; ``PYTHONPATH=<other checkout>`` measures another version of app/.
"""

from __future__ import annotations

import argparse
import os
import platform
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time

import httpx
import uvicorn

from app.main import create_app
from app.settings import Settings
from benchmarks.common import CHROMIUM, SCRIPT, user_chromium
from benchmarks.common import CHROMIUM_FLAGS as FLAGS


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Lab:
    """The whole lab on free ports, in a background thread."""

    def __init__(self, **settings):
        self.port = free_port()
        self.app = create_app(Settings(port=self.port, viewer_port=0, **settings))
        self.server = uvicorn.Server(uvicorn.Config(self.app, host="127.0.0.1", port=self.port, log_level="warning"))
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self):
        self.thread.start()
        while not self.server.started:
            time.sleep(0.05)
        self.api = f"http://127.0.0.1:{self.port}"
        return self

    def __exit__(self, *exc):
        self.server.should_exit = True
        self.thread.join(15)


def viewer_rate(seconds: float, chromium: str) -> dict[str, float]:
    """Live pace with one tab: the server's frames (and those that carry a new arm pose), the
    websocket frames the page receives, its rendered frames and the arm moves among them.

    A move is counted when a rendered frame (a requestAnimationFrame tick) shows another end-effector
    position than the frame before: what a user sees. (Polling with setInterval, as this benchmark
    did first, undercounts: while the page renders, Chromium runs a 4 ms interval only about every
    45 ms, and counted 14 Hz where the rendered frames showed 20-25 Hz.)
    """
    from playwright.sync_api import sync_playwright

    from app.viewer.viewer import playback_step

    with Lab(pace="live", speed=1.0) as lab, sync_playwright() as p:
        viewer = lab.app.state.viewer
        poses: list[tuple[int, int]] = []  # (playback id, step) of every server frame
        frame = viewer.frame

        def frame_and_pose() -> None:
            pb = viewer.engine.snapshot().playback
            poses.append((id(pb), playback_step(pb, time.monotonic()) if pb is not None else -1))
            frame()

        viewer.frame = frame_and_pose
        browser = p.chromium.launch(executable_path=chromium, args=FLAGS)
        page = browser.new_page(viewport={"width": 800, "height": 450})
        ws_frames = []
        page.on("websocket", lambda ws: ws.on("framereceived", lambda _: ws_frames.append(time.monotonic())))
        page.goto(f"http://127.0.0.1:{viewer.port}/")
        page.wait_for_function("() => !document.body.innerText.includes('Connecting...')", timeout=30000)
        page.wait_for_function(
            "() => window.__viserMutable && window.__viserMutable.nodeRefFromName['/arm/ee']", timeout=30000
        )
        httpx.post(lab.api + "/api/learning/start", headers=SCRIPT)
        time.sleep(2.0)  # past the first playback's start
        n0, t0 = len(poses), time.monotonic()
        moves, rendered = page.evaluate(
            """(ms) => new Promise(resolve => {
            let moves = 0, rendered = 0, last = null, done = false;
            const frame = () => {
                rendered++;
                const p = window.__viserMutable.nodeRefFromName['/arm/ee'].position;
                const key = p.x + ',' + p.y;
                if (key !== last) { moves++; last = key; }
                if (!done) requestAnimationFrame(frame);
            };
            requestAnimationFrame(frame);
            setTimeout(() => { done = true; resolve([moves, rendered]); }, ms);
        })""",
            int(seconds * 1000),
        )
        t1 = time.monotonic()
        seen = poses[n0:]
        received = sum(1 for t in ws_frames if t0 <= t <= t1)
        browser.close()
    dt = t1 - t0
    new_pose = sum(1 for a, b in zip(seen, seen[1:]) if a != b)
    return {
        "server render loop [Hz]": len(seen) / dt,
        "server frames with a new arm pose [Hz]": new_pose / dt,
        "websocket frames received by the page [Hz]": received / dt,
        "page animation frames (renders while moving) [Hz]": rendered / dt,
        "end-effector moves seen in the page [Hz]": moves / dt,
    }


def fast_pace_throughput(seconds: float, chromium: str) -> dict[str, float]:
    """Simulated seconds per wall-clock second in fast pace, with one headless Chromium on the viewer."""
    from playwright.sync_api import sync_playwright

    with Lab(pace="fast") as lab, sync_playwright() as p:
        viewer = lab.app.state.viewer
        browser = p.chromium.launch(executable_path=chromium, args=FLAGS)
        page = browser.new_page(viewport={"width": 800, "height": 450})
        page.goto(f"http://127.0.0.1:{viewer.port}/")
        page.wait_for_function(
            "() => window.__viserMutable && window.__viserMutable.nodeRefFromName['/arm/ee']", timeout=30000
        )
        httpx.post(lab.api + "/api/learning/start", headers=SCRIPT)
        time.sleep(1.0)
        s0 = httpx.get(lab.api + "/api/state").json()
        frames0, t0 = viewer.frames, time.monotonic()
        time.sleep(seconds)
        s1 = httpx.get(lab.api + "/api/state").json()
        frames, t1 = viewer.frames - frames0, time.monotonic()
        browser.close()
    n_targets = len(s1["targets"])
    period = 2.0  # [s], the paper preset's reach and return
    dt = t1 - t0
    return {
        "iterations per second": (s1["iteration"] - s0["iteration"]) / dt,
        "simulated seconds per wall-clock second": (s1["iteration"] - s0["iteration"]) * n_targets * period / dt,
        "viewer server loop [Hz]": frames / dt,
    }


def watch_viewer(port: int, chromium: str):
    """A headless Chromium drawing the viewer page until the generator is closed."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=FLAGS)
        page = browser.new_page(viewport={"width": 800, "height": 450})
        page.goto(f"http://127.0.0.1:{port}/")
        page.wait_for_function(
            "() => window.__viserMutable && window.__viserMutable.nodeRefFromName['/arm/ee']", timeout=30000
        )
        yield
        browser.close()


def rest_latency(n: int, chromium: str | None = None) -> dict[str, tuple[float, float]]:
    """The lab in its own process (as users run it), measured from this one; with chromium, a
    headless browser draws the viewer meanwhile."""
    port = free_port()
    cmd = [sys.executable, "-m", "app.cli", "--port", str(port), "--viewer-port", "0", "--pace", "fast"]
    if os.environ.get("BENCH_NO_VIEWER"):
        cmd.append("--no-viewer")
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    out = {}
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10, headers=SCRIPT) as client:
            deadline = time.monotonic() + 60
            while True:
                try:
                    if client.get("/api/health").status_code == 200:
                        break
                except httpx.TransportError:
                    pass
                if time.monotonic() > deadline or proc.poll() is not None:
                    raise RuntimeError("the lab did not start")
                time.sleep(0.1)
            watcher = None
            if chromium is not None:
                watcher = watch_viewer(client.get("/api/info").json()["viewer_port"], chromium)
                next(watcher)
            client.post("/api/learning/start")
            time.sleep(1.0)
            requests = {
                "GET /api/state": lambda: client.get("/api/state"),
                "GET /api/history": lambda: client.get("/api/history"),
                "PATCH /api/config": lambda: client.patch("/api/config", json={"speed": 4.0}),
            }
            for name, call in requests.items():
                ms = []
                for _ in range(n):
                    t = time.perf_counter()
                    r = call()
                    ms.append((time.perf_counter() - t) * 1e3)
                    assert r.status_code == 200, r.text
                ms.sort()
                out[name] = (statistics.median(ms), ms[int(0.99 * (len(ms) - 1))])
            it = client.get("/api/state").json()["iteration"]
            if watcher is not None:
                watcher.close()
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(20)
    out["(iterations learned meanwhile)"] = (float(it), float(it))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=6.0, help="viewer measurement window [s]")
    parser.add_argument("--requests", type=int, default=400, help="requests per REST route")
    parser.add_argument("--chromium", default=CHROMIUM)
    parser.add_argument("--root-browser", action="store_true", help="let Chromium raise its priority as root")
    parser.add_argument("--browser", action="store_true", help="also measure REST with a browser on the viewer")
    args = parser.parse_args()
    chromium_path = args.chromium
    if os.path.exists(args.chromium) and not args.root_browser:
        args.chromium = user_chromium(args.chromium)  # see benchmarks.common.user_chromium
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"{platform.system()} {platform.release()}"
    )
    if os.path.exists(chromium_path) and args.seconds > 0:
        rates = viewer_rate(args.seconds, args.chromium)
        print("\nviewer, live pace, one headless Chromium (software WebGL)   target >= 20 Hz")
        for k, v in rates.items():
            print(f"  {k:<48} {v:7.1f}")
        print(
            "  (the server sends at the loop's rate; a frame without a new pose is one where a playback has\n"
            "   ended and the engine computes the next execution. Headless Chromium renders with SwiftShader\n"
            "   on the CPU and applies queued updates once per render, so the arm moves at most at the page's\n"
            "   render rate. A browser with a GPU renders at its display rate.)"
        )
        fast = fast_pace_throughput(max(args.seconds, 5.0), args.chromium)
        print("\nfast pace, viewer on, one headless Chromium   target >= 50 simulated s per s, viewer >= 20 Hz")
        for k, v in fast.items():
            print(f"  {k:<48} {v:7.1f}")
    else:
        print(f"\n(viewer benchmark skipped: --seconds 0 or no {args.chromium})")
    runs = [("viewer on, no browser", None)]
    if args.browser and os.path.exists(chromium_path):
        runs.append(("viewer on, one headless Chromium drawing it", args.chromium))
    for title, chromium in runs:
        lat = rest_latency(args.requests, chromium)
        print(f"\nREST over HTTP while learning in fast pace, {title}")
        print(f"  {'':<48} p50 [ms]  p99 [ms]  (target p99 <= 20)")
        for k, (p50, p99) in lat.items():
            if k.startswith("("):
                print(f"  {k:<48} {int(p50)}")
            else:
                print(f"  {k:<48} {p50:8.2f}  {p99:8.2f}")
    print("  (PATCH waits for the engine to apply it, between two slices of the batch under way.)")


if __name__ == "__main__":
    main()
