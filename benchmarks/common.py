"""Shared helpers of the benchmarks: a median timer, a table printer and how to start Chromium.

The benchmarks run by hand, never in CI; the browser tests take their Chromium flags from here.
"""

from __future__ import annotations

import atexit
import os
import platform
import shutil
import tempfile
import time
from collections.abc import Callable

SCRIPT = {"X-CMP-Lab": "1"}  # what a script sends with every request so that its writes pass (README, Access)
CHROMIUM = "/usr/bin/chromium"  # Debian's, as the browser tests use
CHROMIUM_FLAGS = [  # headless, no GPU; without the networking flags it keeps dialling out (../shared/BROWSER.md)
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def user_chromium(chromium: str = CHROMIUM) -> str:
    """A Chromium that schedules itself as a user's browser does, for benchmarks run as root.

    Run as root, Chromium raises its compositor threads to nice -8, above every other program,
    which a browser without privileges cannot do; on a 2-core machine that software-renders
    WebGL it then takes the CPU from the lab it is measuring. This returns a wrapper that starts
    it without CAP_SYS_NICE (util-linux ``setpriv``), or ``chromium`` itself when not root.
    """
    setpriv = shutil.which("setpriv")
    if os.geteuid() != 0 or setpriv is None:
        return chromium
    fd, path = tempfile.mkstemp(prefix="chromium-user-", suffix=".sh")
    with os.fdopen(fd, "w") as f:
        f.write(f'#!/bin/sh\nexec {setpriv} --inh-caps=-sys_nice --bounding-set=-sys_nice {chromium} "$@"\n')
    os.chmod(path, 0o755)
    atexit.register(os.unlink, path)
    return path


def whole_history(client) -> list[dict]:
    """Every iteration of ``GET /api/history``, page after page (``next`` until null)."""
    rows: list[dict] = []
    since: int | None = 0
    while since is not None:
        page = client.get("/api/history", params={"since": since, "limit": 10_000}).json()
        rows += page["iterations"]
        since = page["next"]
    return rows


def median_time(fn: Callable[[], object], repeats: int = 30, warmup: int = 2) -> float:
    """Median wall-clock seconds of ``fn()`` over ``repeats`` calls, after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    times.sort()
    return times[len(times) // 2]


def machine() -> str:
    import os

    return f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"


def table(rows: list[tuple[str, str, str, str]], title: str) -> str:
    """Rows of (measure, ours, baseline, ratio) as aligned text."""
    head = ("measure", "ours", "baseline", "ratio")
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(4)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    lines = [title, fmt.format(*head), fmt.format(*("-" * w for w in widths))]
    lines += [fmt.format(*r) for r in rows]
    return "\n".join(lines)


def us(seconds: float) -> str:
    return f"{seconds * 1e6:.2f} µs"


def ms(seconds: float) -> str:
    return f"{seconds * 1e3:.2f} ms"
