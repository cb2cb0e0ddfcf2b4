"""No web page but the lab's own may drive it: cross-site writes, DNS-rebound hosts and foreign
websockets are refused with a reason and change nothing; the lab's own origins, its names,
``--allowed-host`` and scripts without an Origin header keep working (REST and viewer)."""

from __future__ import annotations

import argparse
import inspect
import socket

import httpx
import pytest
import viser
from support import SCRIPT, ViserTab, fast, lab_client, poll

from app import server
from app.api.site_guard import NEEDS_JSON_OR_HEADER
from app.background import BackgroundServer
from app.main import create_app
from app.origins import Sites, split_host
from app.viewer import handshake

EVIL = "http://evil.example"


def status(client) -> str:
    return client.get("/api/state").json()["status"]


@pytest.fixture
def client():
    with lab_client(create_app(fast(n_targets=1))) as c:
        yield c


@pytest.mark.parametrize("origin", [EVIL, "null", "http://127.0.0.1:9999", "https://127.0.0.1:8000"])
def test_a_write_from_another_site_is_refused_and_changes_nothing(client, origin):
    """Start, step, a config change with a foreign Origin (even as JSON, with the header): 403 naming it; lab idle."""
    kp = client.get("/api/state").json()["gains"]["kp"]
    for r in (
        client.post("/api/learning/start", headers={"Origin": origin}),
        client.post("/api/learning/step", json={}, headers={"Origin": origin}),
        client.patch("/api/config", json={"gains": {"kp": 150.0}}, headers={"Origin": origin}),
    ):
        assert r.status_code == 403
        assert f"Origin {origin!r}" in r.json()["message"] and "cross-site" in r.json()["message"]
    state = client.get("/api/state").json()
    assert state["status"] == "idle" and state["iteration"] == 0 and state["gains"]["kp"] == kp


def test_a_simple_request_cannot_act_even_without_an_origin():
    """A body-less POST, a form post, a text/plain POST without the header: 403 saying what a write needs; lab idle."""
    with lab_client(create_app(fast(n_targets=1)), headers={}) as bare:
        assert bare.post("/api/learning/start").status_code == 403
        r = bare.post("/api/learning/start", data={"a": "1"})  # application/x-www-form-urlencoded
        assert r.status_code == 403 and r.json()["message"] == NEEDS_JSON_OR_HEADER
        r = bare.post("/api/learning/step", content=b"{}", headers={"Content-Type": "text/plain"})
        assert r.status_code == 403 and "X-CMP-Lab: 1" in r.json()["message"]
        assert status(bare) == "idle" and bare.get("/api/state").json()["iteration"] == 0
        # What a script or the lab's own page sends passes: a JSON body, or the header.
        assert bare.post("/api/learning/step", json={}).status_code == 200
        ok = bare.patch("/api/config", json={"speed": 2.0}, headers={"Content-Type": "application/json; charset=utf-8"})
        assert ok.status_code == 200
        assert bare.post("/api/learning/start", headers=SCRIPT).status_code == 200 and status(bare) == "learning"


@pytest.mark.parametrize("host", ["evil.example:8000", "evil.example", "localhost:9999", "127.0.0.1.evil.example:8000"])
def test_a_foreign_host_is_refused_for_reads_and_writes(client, host):
    """A request naming another host (DNS rebinding): 403 naming Host and --allowed-host; nothing read or changed."""
    for r in (
        client.get("/api/state", headers={"Host": host}),
        client.post("/api/learning/start", headers={"Host": host}),
    ):
        assert r.status_code == 403
        assert f"Host {host!r}" in r.json()["message"] and "--allowed-host" in r.json()["message"]
        assert "iteration" not in r.text
    assert status(client) == "idle"


def test_the_labs_own_names_and_origins_pass(client):
    """localhost, 127.0.0.1 and [::1] on the lab's port, and writes from the lab's own page (REST or viewer port)."""
    for host in ("localhost:8000", "127.0.0.1:8000", "[::1]:8000", "LOCALHOST:8000"):
        assert client.get("/api/health", headers={"Host": host}).status_code == 200
    r = client.patch("/api/config", json={"speed": 2.0}, headers={"Origin": "http://localhost:8000"})
    assert r.status_code == 200
    assert client.post("/api/learning/step", headers={"Origin": "http://127.0.0.1:8000"}).status_code == 200


def test_allowed_hosts_add_names_on_every_port_or_one():
    """--allowed-host lab.example admits that name on any port and scheme, lab2.example:9000 on port 9000 only."""
    app = create_app(fast(n_targets=1, allowed_hosts=("lab.example", "lab2.example:9000")))
    with lab_client(app) as c:
        assert c.get("/api/health", headers={"Host": "lab.example"}).status_code == 200
        assert c.get("/api/health", headers={"Host": "lab.example:8443"}).status_code == 200
        assert c.get("/api/health", headers={"Host": "lab2.example:9000"}).status_code == 200
        assert c.get("/api/health", headers={"Host": "lab2.example:9001"}).status_code == 403
        r = c.post("/api/learning/step", headers={"Host": "lab.example", "Origin": "https://lab.example"})
        assert r.status_code == 200
        assert c.post("/api/learning/step", headers={"Origin": "http://lab2.example:9001"}).status_code == 403


def test_beyond_loopback_ip_addresses_pass_names_do_not_and_the_token_still_rules():
    """Bound to 0.0.0.0: any IP literal is the lab's (a rebinding needs a name); writes still need the token."""
    with lab_client(create_app(fast(n_targets=1, host="0.0.0.0", token="s3cret-token"))) as c:
        lan = {"Host": "192.168.1.5:8000", "Origin": "http://192.168.1.5:8000"}
        assert c.get("/api/health", headers=lan).status_code == 200
        assert c.get("/api/health", headers={"Host": "evil.example:8000"}).status_code == 403
        assert c.post("/api/learning/step", headers=lan).status_code == 401
        ok = c.post("/api/learning/step", headers={**lan, "Authorization": "Bearer s3cret-token"})
        assert ok.status_code == 200 and c.get("/api/state").json()["iteration"] == 1


def test_host_names_and_origins_are_parsed_strictly():
    """Ports, brackets and case are understood; a malformed --allowed-host is refused at the command line."""
    assert split_host("[::1]:8000") == ("[::1]", 8000) and split_host("LocalHost") == ("localhost", None)
    assert split_host("::1") == ("[::1]", None)
    for bad in ("", "a:b", "a:0", "[::1", "x/y:1", "a:70000"):
        with pytest.raises(ValueError):
            split_host(bad)
    sites = Sites.of("127.0.0.1")
    assert sites.origin_refusal("http://[::1]:8080", [8000, 8080]) is None
    assert sites.origin_refusal("http://localhost", [8000]) is not None  # port 80 is not the lab's
    assert sites.origin_refusal("javascript:alert(1)", [8000]) is not None
    parser = argparse.ArgumentParser()
    server.add_arguments(parser)
    args = parser.parse_args(["--allowed-host", "lab.example", "--allowed-host", "lab2.example:9000"])
    assert server.settings_of(args).allowed_hosts == ("lab.example", "lab2.example:9000")
    with pytest.raises(SystemExit):
        parser.parse_args(["--allowed-host", "lab.example:notaport"])
    with pytest.raises(ValueError, match="no valid port"):
        create_app(fast(allowed_hosts=("lab.example:notaport",)))


@pytest.mark.slow
def test_scripts_over_a_real_socket_work_and_a_rebound_host_does_not():
    """uvicorn on a free port: httpx without Origin (the README's script) learns; a request for evil.example: 403."""
    with BackgroundServer(create_app(fast(n_targets=1))) as url:
        with httpx.Client(base_url=url, timeout=30, headers=SCRIPT) as lab:
            assert lab.post("/api/learning/step").status_code == 200
            assert lab.get("/api/state").json()["iteration"] == 1
        port = int(url.rsplit(":", 1)[1])
        status_line, body = raw_request(port, f"POST /api/learning/start HTTP/1.1\r\nHost: evil.example:{port}")
        assert " 403 " in status_line and "DNS rebinding" in body
        assert httpx.get(url + "/api/state").json()["status"] == "paused"  # after the step, not learning


# --- the viewer's websocket ---------------------------------------------------------------------


def raw_request(port: int, head: str) -> tuple[str, str]:
    """Send an HTTP request head; (status line, body) of the answer (a 101 is returned at once)."""
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall((head + "\r\nContent-Length: 0\r\n\r\n").encode())
        data = b""
        while b"\r\n\r\n" not in data:
            chunk = s.recv(65536)
            if not chunk:
                break
            data += chunk
        status_line = data.split(b"\r\n", 1)[0].decode()
        if " 101 " in status_line:
            return status_line, ""
        while chunk := s.recv(65536):
            data += chunk
    return status_line, data.split(b"\r\n\r\n", 1)[1].decode()


def upgrade(port: int, host: str, origin: str | None) -> str:
    return (
        f"GET / HTTP/1.1\r\nHost: {host}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
        f"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n"
        f"Sec-WebSocket-Protocol: viser-v{viser.__version__}" + (f"\r\nOrigin: {origin}" if origin else "")
    )


@pytest.fixture
def viewer_lab():
    with lab_client(create_app(fast(n_targets=1, viewer=True))) as c:
        yield c, c.app.state.viewer


def test_a_foreign_websocket_is_refused_before_any_message(viewer_lab):
    """The viewer's websocket with Origin evil.example, or Host evil.example:PORT: 403 and why; no client, lab idle."""
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    client, viewer = viewer_lab
    port = viewer.port
    with pytest.raises(InvalidStatus) as refused:
        connect(f"ws://127.0.0.1:{port}", origin=EVIL, subprotocols=[f"viser-v{viser.__version__}"])
    assert refused.value.response.status_code == 403
    assert b"Origin 'http://evil.example'" in refused.value.response.body
    status_line, body = raw_request(port, upgrade(port, f"evil.example:{port}", f"http://evil.example:{port}"))
    assert " 403 " in status_line and f"Host 'evil.example:{port}'" in body
    status_line, body = raw_request(port, f"GET / HTTP/1.1\r\nHost: evil.example:{port}")  # the page itself
    assert " 403 " in status_line and "DNS rebinding" in body
    assert viewer.guard.refusals == 3 and viewer.server.get_clients() == {}
    assert status(client) == "idle"


def test_the_viewers_own_origin_connects_and_acts(viewer_lab):
    """A tab with the viewer's own Origin (alone or inside the lab's page) connects and its Start starts learning."""
    client, viewer = viewer_lab
    port = viewer.port
    status_line, _ = raw_request(port, upgrade(port, f"localhost:{port}", f"http://localhost:{port}"))
    assert " 101 " in status_line
    assert " 200 " in raw_request(port, f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}")[0]
    tab = ViserTab(port, origin=f"http://127.0.0.1:{port}")
    try:
        tab.click("Start")
        poll(lambda: status(client) == "learning", 20)
    finally:
        tab.close()
    assert viewer.guard.refusals == 0


def test_the_check_sits_where_viser_starts_its_websocket_server(monkeypatch):
    """The one patch point: viser's thread calls websockets' serve with process_request; if not, no viewer starts."""
    source = inspect.getsource(viser.infra._infra.WebsockServer._background_worker)
    assert "websockets.asyncio.server.serve(" in source and "process_request=" in source
    guard = handshake.HandshakeGuard(Sites.of("127.0.0.1"), 8000)
    server_ = handshake.guarded_viser_server(guard, "127.0.0.1", 0)
    try:
        assert guard.installed and handshake.ws_server.serve is handshake._SERVE  # restored after construction
    finally:
        server_.stop()
    stopped = []

    class MovedViser:  # a viser that starts its websocket server some other way
        def __init__(self, **kwargs):
            pass

        def stop(self):
            stopped.append(True)

    monkeypatch.setattr(handshake.viser, "ViserServer", MovedViser)
    with pytest.raises(handshake.ViewerUnguarded, match="not in place"):
        handshake.guarded_viser_server(handshake.HandshakeGuard(Sites.of("127.0.0.1"), 8000), "127.0.0.1", 0)
    assert stopped == [True]
