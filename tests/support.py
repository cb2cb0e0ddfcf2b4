"""Helpers shared by the test files (not a test module): the fast settings, one poll with a
deadline (and the waits built on it), headless Chromium, the lab on free ports, a viewer tab.
The fixtures built on them are in conftest.py."""

from __future__ import annotations

import contextlib
import itertools
import os
import shutil
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import pytest

from app.settings import Settings
from benchmarks.common import CHROMIUM_FLAGS, SCRIPT

Y0 = (1.0, 1.5)  # [m], the paper's start of every reach
SEED = (2.4, -1.7, -0.5)  # [rad], the elbow-up seed of the inverse kinematics
DATA = Path(tempfile.mkdtemp(prefix="cmp-lab-tests-"))
"""Where the test run's labs keep their data: never the user's own (conftest removes it at the end)."""
os.environ["XDG_DATA_HOME"] = str(DATA / "xdg")  # the default library and CMP database of every test lab
_databases = itertools.count()

FAST = Settings(viewer=False, realtime=False, n_targets=2, pace="fast")
"""A lab for tests: no real-time pacing, no viewer, two targets, fast pace (the run's shared default
CMP database: use :func:`fast` for a lab of its own)."""


def private_database() -> Path:
    """A CMP database file of its own for one test lab (not created yet)."""
    return DATA / f"cmps-{next(_databases)}.sqlite"


def lab_client(app, **kwargs):
    """A TestClient that talks to the app as a script does: to its own address, with :data:`SCRIPT`."""
    from fastapi.testclient import TestClient

    kwargs.setdefault("headers", SCRIPT)
    return TestClient(app, base_url=f"http://127.0.0.1:{app.state.settings.port}", **kwargs)


def fast(**changes) -> Settings:
    """:data:`FAST` with some settings changed and a CMP database of its own; with ``viewer=True``
    the viewer takes a free port."""
    if changes.get("viewer"):
        changes.setdefault("viewer_port", 0)
    changes.setdefault("database", private_database())
    return replace(FAST, **changes)


CHROMIUM = os.environ.get("CMP_LAB_CHROMIUM", "/usr/bin/chromium")
FLAGS = CHROMIUM_FLAGS  # one copy, in benchmarks/common.py (../shared/BROWSER.md says why each)


def require_chromium() -> None:
    """Skip without Chromium, except with CI=true, where a missing browser is a failure."""
    if Path(CHROMIUM).exists() or shutil.which(CHROMIUM):
        return
    message = f"{CHROMIUM} not found (apt-get install -y chromium)"
    if os.environ.get("CI") == "true":
        pytest.fail(message)
    pytest.skip(message)


@contextlib.contextmanager
def running_lab(**settings) -> Iterator[tuple[object, int]]:
    """The whole lab (uvicorn + engine + viser) on free ports in a background thread: (app, REST port)."""
    from app.background import BackgroundServer, free_port
    from app.main import create_app

    port = free_port()
    settings.setdefault("database", private_database())
    app = create_app(Settings(port=port, viewer_port=0, **settings))
    with BackgroundServer(app, port=port):
        yield app, port


def wait_for(engine, predicate, timeout: float = 30.0):
    """Poll the engine's snapshots until predicate(snapshot) holds (returned); fail at the deadline."""

    def last() -> str:
        s = engine.snapshot()
        return f"status {s.status}, error {s.error}"

    return poll(lambda: s if predicate(s := engine.snapshot()) else None, timeout, 0.02, last)


class ViserTab:
    """A viewer tab without a browser: viser's websocket protocol spoken from Python.

    It connects as the page does (the version subprotocol, then a camera message, after which
    viser counts it as a client), keeps every message the server sends it, and sends what the
    page would send when a user clicks, types or drags. The server cannot tell it from a page.
    """

    def __init__(self, port: int, timeout: float = 20.0, origin: str | None = None):
        import viser
        from websockets.sync.client import connect

        self.messages: list[dict] = []
        self._ws = connect(
            f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"], max_size=None, origin=origin
        )
        self._reader = threading.Thread(target=self._read, name="viser-tab", daemon=True)
        self._reader.start()
        from viser import _messages as m

        self.send(
            m.ViewerCameraMessage(
                wxyz=(1.0, 0.0, 0.0, 0.0),
                position=(1.0, -0.9, 3.3),
                fov=1.0,
                near=0.01,
                far=100.0,
                image_height=300,
                image_width=400,
                look_at=(1.0, 1.25, 0.0),
                up_direction=(0.0, 0.0, 1.0),
            )
        )
        self.wait(lambda: self.find("GuiButtonMessage", "Start"), timeout)

    def _read(self) -> None:
        import msgspec
        import zstandard

        unzip = zstandard.ZstdDecompressor()
        try:
            for raw in self._ws:
                assert isinstance(raw, bytes)
                n, k = int.from_bytes(raw[:8], "little"), int.from_bytes(raw[8:16], "little")
                inner = msgspec.msgpack.decode(unzip.decompress(raw[16 : 16 + k], max_output_size=n))
                self.messages.extend(inner["messages"])
        except Exception:  # noqa: BLE001 - the connection closed
            pass

    def send(self, message) -> None:
        import msgspec

        self._ws.send(msgspec.msgpack.encode(message.as_serializable_dict()))

    def find(self, kind: str, label: str) -> str | None:
        """The uuid of the widget of this kind and label the server has shown this tab, or None."""
        for msg in list(self.messages):
            if msg["type"] == kind and msg.get("props", {}).get("label") == label:
                return msg["uuid"]
        return None

    def notifications(self) -> list[str]:
        """Titles and bodies of the notifications shown to this tab."""
        return [
            f"{msg['props']['title']}: {msg['props']['body']}"
            for msg in list(self.messages)
            if msg["type"] == "NotificationShowMessage"
        ]

    def set(self, kind: str, label: str, value) -> None:
        """Change a widget as a user would (a button click is value True)."""
        from viser import _messages as m

        uuid = self.find(kind, label)
        assert uuid is not None, f"no {kind} {label!r} shown to this tab"
        self.send(m.GuiUpdateMessage(uuid, {"value": value}))

    def click(self, label: str) -> None:
        self.set("GuiButtonMessage", label, True)

    def drag(self, name: str, positions) -> None:
        """Drag a transform-controls gizmo through positions (x, y, z), then release it."""
        from viser import _messages as m

        self.send(m.TransformControlsDragStartMessage(name))
        for p in positions:
            self.send(m.TransformControlsUpdateMessage(name, (1.0, 0.0, 0.0, 0.0), tuple(map(float, p))))
        self.send(m.TransformControlsDragEndMessage(name))

    @staticmethod
    def wait(predicate, timeout: float = 20.0):
        return poll(predicate, timeout, 0.02)

    def close(self) -> None:
        self._ws.close()
        self._reader.join(5)


def viewer_lab(settings: Settings):
    """An engine and its viewer, both started, the viewer drawing without a browser (stop both)."""
    from app.engine.engine import Engine
    from app.viewer.viewer import Viewer

    engine = Engine(settings)
    engine.start()
    viewer = Viewer(engine, settings)
    viewer.draw_without_clients = True
    viewer.start()
    return engine, viewer


def step_and_wait_until_still(engine, viewer) -> None:
    """One execution, then until its playback's last step is drawn (frames counted before that
    step may all have come before it), so that the arm stands still from here on."""
    from app.engine import commands as c
    from app.viewer.viewer import playback_step

    engine.call(c.Step())
    pb = engine.snapshot().playback
    poll(lambda: playback_step(pb, time.monotonic()) == len(pb.execution.t) - 1)
    ended = viewer.frames
    poll(lambda: viewer.frames > ended + 2)


def positions_sent(viewer, monkeypatch, cls: type, frames: int = 10) -> list[str]:
    """The names of the scene nodes of class ``cls`` (and its subclasses) whose position the
    viewer sets over its next ``frames`` frames."""
    sent: list[str] = []
    prop = next(vars(k)["position"] for k in cls.__mro__ if "position" in vars(k))
    monkeypatch.setattr(cls, "position", property(prop.fget, lambda h, v: (sent.append(h.name), prop.fset(h, v))))
    n = viewer.frames
    poll(lambda: viewer.frames >= n + frames)
    return sent


def poll(fn, timeout: float = 30.0, every: float = 0.05, explain=None):
    """fn() until it returns something truthy (returned); fail at the deadline, saying explain()."""
    deadline = time.monotonic() + timeout
    while True:
        value = fn()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(f"condition not met within {timeout} s" + (f": {explain()}" if explain else ""))
        time.sleep(every)


def poll_state(client, predicate, timeout: float = 60.0) -> dict:
    """GET /api/state until predicate(state) holds; fail at the deadline with the last state."""
    return poll(
        lambda: s if predicate(s := client.get("/api/state").json()) else None,
        timeout,
        explain=lambda: client.get("/api/state").json(),
    )


@contextlib.contextmanager
def browser_lab(n_targets: int, **settings) -> Iterator[dict]:
    """The whole lab for browser tests, fast pace unless told: its app and the REST and viewer URLs."""
    require_chromium()
    with running_lab(**{"pace": "fast", **settings}, n_targets=n_targets) as (app, port):
        yield {"api": f"http://127.0.0.1:{port}", "viewer": f"http://127.0.0.1:{app.state.viewer.port}/", "app": app}


def wait_connected(page, timeout_ms: int = 30_000) -> None:
    """Until a viewer page (or frame) has its websocket: viser shows 'Connecting...' before."""
    page.wait_for_function("() => !document.body.innerText.includes('Connecting...')", timeout=timeout_ms)


@contextlib.contextmanager
def html_site(page_for) -> Iterator[str]:
    """A site of another origin served by a thread of this process: ``page_for(path, port)`` gives
    the HTML bytes of each GET. Yields ``http://127.0.0.1:<free port>/``."""
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

    class Page(BaseHTTPRequestHandler):
        def do_GET(self) -> None:  # noqa: N802 - http.server's name
            body = page_for(self.path, self.server.server_address[1])
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args) -> None:
            pass

    httpd = ThreadingHTTPServer(("127.0.0.1", 0), Page)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{httpd.server_address[1]}/"
    finally:
        httpd.shutdown()
        httpd.server_close()
        thread.join(5)
