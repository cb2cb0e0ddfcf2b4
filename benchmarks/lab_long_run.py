"""The lab left learning in fast pace: does the error settle, as `reproduce --no-bump` says it does?

    python -m benchmarks.lab_long_run --minutes 10 [--viewer] [--preset paper]

Starts ``cmp-lab`` on free ports (REST only unless ``--viewer``), presses Start in fast pace, and
after the given time reads ``GET /api/history`` (page after page): the mean RMS error at iteration 25, the largest
mean over every later iteration (and where), the number of diverged iterations, and the
iterations learned. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import time

import httpx

from benchmarks.common import SCRIPT, whole_history


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--viewer", action="store_true", help="run the viewer too (no browser attached)")
    p.add_argument("--preset", default="paper")
    args = p.parse_args()
    port, vport = _free_port(), _free_port()
    cmd = [sys.executable, "-m", "app.cli", "--port", str(port), "--pace", "fast"]
    cmd += ["--viewer-port", str(vport)] if args.viewer else ["--no-viewer"]
    lab = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=os.environ.copy())
    try:
        client = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30, headers=SCRIPT)
        deadline = time.monotonic() + 60
        while True:
            try:
                client.get("/api/health")
                break
            except httpx.TransportError:
                if time.monotonic() > deadline or lab.poll() is not None:
                    raise SystemExit("the lab did not start") from None
                time.sleep(0.2)
        if args.preset != "paper":
            client.post("/api/presets", json={"name": args.preset}).raise_for_status()
        client.post("/api/learning/start").raise_for_status()
        time.sleep(args.minutes * 60)
        client.post("/api/learning/pause")
        state = client.get("/api/state").json()
        rows = whole_history(client)
    finally:
        lab.terminate()
        lab.wait(30)
    means = [r["mean_rms_error_m"] for r in rows]
    diverged = sum(1 for r in rows if r["diverged"])
    out: dict = {"minutes": args.minutes, "iterations": len(rows), "status": state["status"], "diverged": diverged}
    if len(means) > 25:
        after = means[25:]
        i = max(range(len(after)), key=after.__getitem__)
        out |= {
            "mean_at_25_mm": means[24] * 1e3,
            "max_mean_after_25_mm": after[i] * 1e3,
            "at_iteration": i + 26,
            "ratio": after[i] / means[24],
            "last_mm": means[-1] * 1e3,
        }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
