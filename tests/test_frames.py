"""No other web site may frame the lab (clickjacking): every response of the REST app and of the
viewer says that only the lab's own pages may frame it (CSP ``frame-ancestors``; on REST also
``X-Frame-Options``), with ``nosniff`` and ``no-referrer``. The browser's side of it is in
test_e2e_frames.py."""

from __future__ import annotations

import httpx
import pytest
from support import fast, lab_client

from app.main import create_app
from app.origins import Sites

EVIL = "http://evil.example"


def frame_ancestors(response) -> list[str]:
    """The sources of the response's frame-ancestors directive (its one CSP header)."""
    assert len(response.headers.get_list("content-security-policy")) == 1
    for directive in response.headers["content-security-policy"].split(";"):
        name, *sources = directive.split()
        if name == "frame-ancestors":
            return sources
    raise AssertionError(f"no frame-ancestors in {response.headers['content-security-policy']!r}")


def assert_only_the_lab_frames(response, rest_port: int, viewer_port: int | None, rest: bool = True) -> None:
    sources = frame_ancestors(response)
    lab = {f"http://{name}:{port}" for name in ("localhost", "127.0.0.1") for port in (rest_port, viewer_port) if port}
    assert set(sources) == {"'self'"} | lab, sources
    assert not any("*" in s or "evil" in s for s in sources)
    assert response.headers.get("x-frame-options") == ("SAMEORIGIN" if rest else None)
    assert response.headers["x-content-type-options"] == "nosniff"
    assert response.headers["referrer-policy"] == "no-referrer"


@pytest.fixture
def viewer_lab():
    with lab_client(create_app(fast(n_targets=1, viewer=True)), raise_server_exceptions=False) as c:
        yield c, c.app.state.viewer.port


def test_every_rest_response_says_only_the_lab_may_frame_it(viewer_lab):
    """/, an API route, a 404, a 403 of the site guard, a 422 and /docs: frame-ancestors of the lab's two origins."""
    client, viewer_port = viewer_lab
    answers = [
        (200, client.get("/")),
        (200, client.get("/api/state")),
        (404, client.get("/api/no-such-route")),
        (403, client.post("/api/learning/start", headers={"Origin": EVIL})),
        (422, client.patch("/api/config", json={"gains": {"kp": "much"}})),
    ]
    page = answers[0][1]
    assert page.headers["content-type"].startswith("text/html") and 'createElement("iframe")' in page.text
    for expected, r in answers:
        assert r.status_code == expected, r.text
        assert_only_the_lab_frames(r, 8000, viewer_port)
    docs = client.get("/docs")
    assert docs.status_code == 200
    assert_only_the_lab_frames(docs, 8000, viewer_port)
    assert "img-src 'self' data: blob:" in docs.headers["content-security-policy"]  # kept offline, one header
    assert "img-src" not in page.headers["content-security-policy"]


def test_an_unexpected_error_is_a_500_that_no_site_may_frame_either(viewer_lab, monkeypatch):
    """An exception no handler knows: a 500 with a message and the same headers (Starlette's own has none)."""
    client, viewer_port = viewer_lab

    def broken():
        raise RuntimeError("boom")

    monkeypatch.setattr(client.app.state.engine, "bodies", broken)
    r = client.get("/api/state")
    assert r.status_code == 500 and "unexpected error" in r.json()["message"]
    assert_only_the_lab_frames(r, 8000, viewer_port)


def test_the_viewers_answers_say_only_the_lab_may_frame_them(viewer_lab):
    """The viewer's index (viser 1.1.1 serves one self-contained page), a 404, a 403, over its socket:
    the lab's frame-ancestors (the REST port's page among them), no X-Frame-Options (it could not
    allow that page). Fails if a viser upgrade serves its page past app.viewer.handshake's wrapper."""
    client, port = viewer_lab
    base = f"http://127.0.0.1:{port}"
    index = httpx.get(base + "/")
    assert index.status_code == 200 and "<html" in index.text.lower()
    answers = [
        index,
        httpx.get(base + "/no-such-file"),
        httpx.get(base + "/", headers={"Host": f"evil.example:{port}"}),
    ]
    assert [r.status_code for r in answers] == [200, 404, 403]
    for r in answers:
        assert_only_the_lab_frames(r, 8000, port, rest=False)


def test_the_frame_policy_names_the_labs_own_origins_only():
    """Bound to 0.0.0.0: the request's IP literal joins; --allowed-host in both schemes; no IPv6 (no CSP syntax)."""
    sites = Sites.of("0.0.0.0", ["lab.example", "lab2.example:9000"])
    policy = sites.frame_ancestors([8000, 8080], "192.168.1.5:8000").split()
    assert policy[0] == "frame-ancestors" and policy[1] == "'self'"
    assert {"http://192.168.1.5:8000", "http://192.168.1.5:8080", "http://localhost:8080"} <= set(policy)
    assert {"http://lab.example:*", "https://lab.example:*", "https://lab2.example:9000"} <= set(policy)
    assert not any("[" in s for s in policy)
    loopback = Sites.of("127.0.0.1").frame_ancestors([8000], "evil.example:8000")  # a name not the lab's
    assert loopback == "frame-ancestors 'self' http://127.0.0.1:8000 http://localhost:8000"
