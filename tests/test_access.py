"""Access: loopback by default; beyond it writes need the token, reads stay open; CORS only for the
lab's own origins; bodies over the limit are a 413; a slow upload does not hold up the engine."""

from __future__ import annotations

import socket

import httpx
import pytest
from support import SCRIPT, fast, lab_client

from app import server
from app.background import BackgroundServer
from app.main import announce, create_app
from app.settings import TOKEN_ENV, Settings, is_loopback

PATCH = {"gains": {"kp": 150.0}}


def test_both_servers_bind_loopback_by_default():
    """Settings and the command line default to 127.0.0.1 for REST and viewer (viser's own default is 0.0.0.0)."""
    import argparse

    assert Settings().host == "127.0.0.1"
    parser = argparse.ArgumentParser()
    server.add_arguments(parser)
    assert parser.parse_args([]).host == "127.0.0.1"
    from app.viewer.viewer import Viewer

    engine_settings = fast(n_targets=1, viewer=True)
    from app.engine.engine import Engine

    engine = Engine(engine_settings)
    viewer = Viewer(engine, engine_settings)
    try:
        with socket.create_connection(("127.0.0.1", viewer.port), timeout=5):
            pass
        assert viewer.server.get_host() == "127.0.0.1"
    finally:
        viewer.stop()


@pytest.mark.parametrize("host, loop", [("127.0.0.1", True), ("localhost", True), ("::1", True), ("0.0.0.0", False)])
def test_loopback_detection(host, loop):
    """127.x, ::1 and localhost are loopback; 0.0.0.0 (every interface) is not."""
    assert is_loopback(host) is loop


def test_on_loopback_writes_need_no_token():
    """Bound to 127.0.0.1 the lab asks for no token."""
    with lab_client(create_app(fast(n_targets=1))) as client:
        assert client.app.state.token is None
        assert client.patch("/api/config", json=PATCH).status_code == 200


def test_beyond_loopback_writes_need_the_token_and_reads_stay_open():
    """Bound to 0.0.0.0: GETs pass; a write without or with a wrong token is 401 and changes nothing."""
    with lab_client(create_app(fast(n_targets=1, host="0.0.0.0", token="s3cret-token"))) as client:
        kp = client.get("/api/state").json()["gains"]["kp"]
        assert client.get("/api/history").status_code == 200 and client.get("/api/cmp").status_code == 200
        r = client.patch("/api/config", json=PATCH)
        assert r.status_code == 401 and "token" in r.json()["message"]
        assert client.patch("/api/config", json=PATCH, headers={"Authorization": "Bearer wrong"}).status_code == 401
        assert client.post("/api/learning/start").status_code == 401
        assert client.delete("/api/library/x").status_code == 401
        assert (
            client.get("/api/state").json()["gains"]["kp"] == kp and client.get("/api/state").json()["status"] == "idle"
        )
        ok = client.patch("/api/config", json=PATCH, headers={"Authorization": "Bearer s3cret-token"})
        assert ok.status_code == 200 and ok.json()["gains"]["kp"] == 150.0
        r = client.patch("/api/config", json={"gains": {"kp": 160.0}}, headers={"X-CMP-Lab-Token": "s3cret-token"})
        assert r.status_code == 200


def test_token_from_the_environment_or_generated_and_printed(monkeypatch, capsys):
    """No --token: $CMP_LAB_TOKEN is used; without it a random token is generated and announced."""
    monkeypatch.setenv(TOKEN_ENV, "from-env")
    assert create_app(fast(n_targets=1, host="0.0.0.0")).state.token == "from-env"
    monkeypatch.delenv(TOKEN_ENV)
    token = create_app(fast(n_targets=1, host="0.0.0.0")).state.token
    assert isinstance(token, str) and len(token) >= 24
    assert create_app(fast(n_targets=1, host="0.0.0.0")).state.token != token
    announce(fast(n_targets=1, host="0.0.0.0"), None, token)
    assert token in capsys.readouterr().out


def test_cors_allows_only_the_labs_own_origins():
    """A request from the lab's own page gets CORS headers; one from another site does not, and its preflight fails."""
    with lab_client(create_app(fast(n_targets=1, port=8000))) as client:
        own = client.get("/api/state", headers={"Origin": "http://127.0.0.1:8000"})
        assert own.headers.get("access-control-allow-origin") == "http://127.0.0.1:8000"
        assert client.get("/api/state", headers={"Origin": "http://localhost:8000"}).headers.get(
            "access-control-allow-origin"
        )
        other = client.get("/api/state", headers={"Origin": "http://evil.example"})
        assert "access-control-allow-origin" not in other.headers
        pre = client.options(
            "/api/config", headers={"Origin": "http://evil.example", "Access-Control-Request-Method": "PATCH"}
        )
        assert pre.status_code == 400 and "access-control-allow-origin" not in pre.headers


def test_oversized_bodies_are_413_with_the_limit_and_change_nothing():
    """A 2.5 MB body (declared or chunked) is refused with 413 naming the 2 MB limit; the lab is unchanged."""
    with lab_client(create_app(fast(n_targets=1))) as client:
        before = client.get("/api/state").json()
        big = b'{"targets": [' + b"[1.8, 1.2]," * 250_000 + b"[1.8, 1.2]]}"
        assert len(big) > 2 * 1024 * 1024
        r = client.put("/api/targets", content=big, headers={"content-type": "application/json"})
        assert r.status_code == 413 and str(2 * 1024 * 1024) in r.json()["message"]

        def chunks():
            for i in range(0, len(big), 65536):
                yield big[i : i + 65536]

        r = client.put("/api/targets", content=chunks(), headers={"content-type": "application/json"})
        assert r.status_code == 413
        after = client.get("/api/state").json()
        assert after["targets"] == before["targets"] and client.get("/api/health").json() == {"status": "ok"}
        # A large body under the limit still goes through to validation.
        r = client.post("/api/demonstrations", json={"dt": 0.01, "positions": [[1.0, 1.5]] * 20001})
        assert r.status_code == 422 and "at most 20000" in r.json()["message"]


def test_a_slow_upload_does_not_block_the_engine_or_other_clients():
    """A client that sends half a body and stalls: meanwhile other requests are served and learning steps."""
    with BackgroundServer(create_app(fast(n_targets=1))) as url:
        port = int(url.rsplit(":", 1)[1])
        slow = socket.create_connection(("127.0.0.1", port), timeout=10)
        try:
            slow.sendall(
                b"PATCH /api/config HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                b"Content-Length: 100000\r\n\r\n" + b'{"gains": {"kp": 1'
            )
            with httpx.Client(base_url=url, timeout=20, headers=SCRIPT) as client:
                for _ in range(3):
                    assert client.post("/api/learning/step").status_code == 200
                assert client.get("/api/state").json()["iteration"] == 3
        finally:
            slow.close()
