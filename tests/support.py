"""Helpers shared by the test files (not a test module): headless Chromium, the lab on free
ports, and polling an engine's snapshots with a deadline."""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

CHROMIUM = os.environ.get("CMP_LAB_CHROMIUM", "/usr/bin/chromium")
FLAGS = [  # ../shared/BROWSER.md: without the networking flags Chromium keeps dialling out
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def require_chromium() -> None:
    """Skip without Chromium, except with CI=true, where a missing browser is a failure."""
    if Path(CHROMIUM).exists() or shutil.which(CHROMIUM):
        return
    message = f"{CHROMIUM} not found (apt-get install -y chromium)"
    if os.environ.get("CI") == "true":
        pytest.fail(message)
    pytest.skip(message)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def running_lab(**settings) -> Iterator[tuple[object, int]]:
    """The whole lab (uvicorn + engine + viser) on free ports in a background thread: (app, REST port)."""
    import uvicorn

    from app.api import create_app
    from app.settings import Settings

    port = free_port()
    app = create_app(Settings(port=port, viewer_port=0, **settings))
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started:
        assert time.monotonic() < deadline and thread.is_alive(), "uvicorn did not start"
        time.sleep(0.05)
    try:
        yield app, port
    finally:
        server.should_exit = True
        thread.join(15)


def wait_for(engine, predicate, timeout: float = 30.0):
    """Poll the engine's snapshots until predicate(snapshot) holds; fail at the deadline."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        snap = engine.snapshot()
        if predicate(snap):
            return snap
        time.sleep(0.02)
    last = engine.snapshot()
    raise AssertionError(f"condition not met within {timeout} s; status {last.status}, error {last.error}")
