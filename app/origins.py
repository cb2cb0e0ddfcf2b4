"""Which Host names and Origins are the lab's own: the one allowlist behind the checks of the REST
API (:mod:`app.api.site_guard`) and of the viewer's websocket (:mod:`app.viewer.handshake`).

Two attacks from a web page the user has open elsewhere, and what stops each:

- **DNS rebinding**: ``evil.example`` resolves to 127.0.0.1, so its page is same-origin with the
  lab and may read and write everything. Its requests carry ``Host: evil.example:PORT``; the lab
  answers only to its own names (:meth:`Sites.host_refusal`), as Jupyter Server and Starlette's
  ``TrustedHostMiddleware`` do.
- **Cross-site requests** (CSRF, and websocket hijacking, which no CORS covers: RFC 6455 §10.2):
  a browser names the page that sent a request in ``Origin``; a write or a websocket whose Origin
  is present and not the lab's own is refused (:meth:`Sites.origin_refusal`), as the OWASP CSRF
  guidance advises. Scripts (curl, httpx) send no Origin and pass.

The lab's own names are ``localhost``, any loopback address (``127.0.0.1``, ``[::1]``), the bound
address, and every ``--allowed-host``. Bound to every interface (``0.0.0.0``, ``::``), any IP
literal and this machine's host name are its own as well: a rebinding attack needs a name of its
own, never an address. The loopback names and the bound address are the lab's own on the lab's
ports (REST and viewer); an ``--allowed-host NAME`` on every port and scheme (a proxy in front of
the lab, TLS or not), ``NAME:PORT`` on that port only.
"""

from __future__ import annotations

import ipaddress
import socket
from collections.abc import Iterable
from dataclasses import dataclass

WILDCARDS = frozenset({"0.0.0.0", "::", ""})
LOOPBACK_NAMES = ("localhost", "127.0.0.1", "[::1]")
# Sent with the frame-ancestors policy on every response of both servers (REST and viewer): no
# guessing of content types, and no page URL of the lab passed on to the sites it links to.
PAGE_HEADERS = (("X-Content-Type-Options", "nosniff"), ("Referrer-Policy", "no-referrer"))


def split_host(value: str) -> tuple[str, int | None]:
    """``name[:port]`` (IPv6 in brackets) as (lower-case name, port or None); ValueError if malformed."""
    value = value.strip().lower()
    if value.startswith("["):
        end = value.find("]")
        if end < 0:
            raise ValueError(f"unclosed '[' in {value!r}")
        name, rest = value[: end + 1], value[end + 1 :]
        if rest and not rest.startswith(":"):
            raise ValueError(f"unexpected {rest!r} after {name}")
        port = rest[1:] if rest else None
    elif value.count(":") > 1:  # a bare IPv6 address (only in settings, never in a Host header)
        name, port = f"[{value}]", None
    else:
        name, _, port = value.partition(":")
        port = port if ":" in value else None
    if not name or any(c in name for c in "/?#@ "):
        raise ValueError(f"{value!r} is not a host name")
    if port is None:
        return name, None
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"{value!r} has no valid port")
    return name, int(port)


def _is_ip(name: str) -> bool:
    try:
        ipaddress.ip_address(name.strip("[]"))
    except ValueError:
        return False
    return True


def _is_loopback_ip(name: str) -> bool:
    try:
        return ipaddress.ip_address(name.strip("[]")).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class Sites:
    """The lab's own names (see the module docstring); ports come with each check."""

    names: frozenset[str]  # own on the lab's ports
    extra: frozenset[tuple[str, int | None]]  # --allowed-host: (name, port or None for every port)
    any_ip: bool = False  # bound to every interface: every IP literal is own too

    @classmethod
    def of(cls, host: str, allowed_hosts: Iterable[str] = ()) -> Sites:
        """The allowlist of a lab bound to ``host`` with these ``--allowed-host`` entries."""
        names = set(LOOPBACK_NAMES)
        wildcard = host in WILDCARDS
        if wildcard:
            names.add(socket.gethostname().lower())
        else:
            names.add(split_host(host)[0])
        return cls(frozenset(names), frozenset(split_host(h) for h in allowed_hosts), wildcard)

    def _own_name(self, name: str) -> bool:
        return name in self.names or _is_loopback_ip(name) or (self.any_ip and _is_ip(name))

    def _allowed(self, name: str, port: int, ports: Iterable[int]) -> bool:
        if self._own_name(name) and port in set(ports):
            return True
        return (name, None) in self.extra or (name, port) in self.extra

    def own_origins(self, ports: Iterable[int]) -> list[str]:
        """The origins named in refusals: the loopback names and the bound address on these ports."""
        ports = sorted(set(ports))
        own = [f"http://{n}:{p}" for n in sorted(self.names) for p in ports]
        return own + [f"*://{n}" + (f":{p}" if p else "") for n, p in sorted(self.extra, key=str)]

    def frame_ancestors(self, ports: Iterable[int], host: str | None = None) -> str:
        """The CSP ``frame-ancestors`` directive: only the lab's own pages may frame this response.

        ``'self'``, ``http://NAME:PORT`` for the lab's names on these ports (and the name in
        ``host``, the request's Host, when it is the lab's own: bound to every interface, an IP
        literal), and every ``--allowed-host`` in http and https (``:*`` when it names no port).
        CSP's host-source grammar has no IPv6 literal (letters, digits, dots and hyphens only),
        so ``[::1]`` is left out: a lab opened as ``http://[::1]:PORT/`` shows no viewer in its
        page (the viewer's own URL still works). Clickjacking: OWASP's cheat sheet.
        """
        names = set(self.names)
        if host is not None:
            try:
                name = split_host(host)[0]
            except ValueError:
                name = ""
            if self._own_name(name):
                names.add(name)
        own = [f"http://{n}:{p}" for n in sorted(names) if not n.startswith("[") for p in sorted(set(ports))]
        extra = [
            f"{scheme}://{n}:{p or '*'}"
            for n, p in sorted(self.extra, key=str)
            if not n.startswith("[")
            for scheme in ("http", "https")
        ]
        return "frame-ancestors " + " ".join(["'self'", *own, *extra])

    def host_refusal(self, host: str | None, ports: Iterable[int]) -> str | None:
        """Why a request with this ``Host`` header is refused, or None if the name is the lab's own."""
        if not host:
            return "a request needs a Host header naming this lab (refused against DNS rebinding)"
        try:
            name, port = split_host(host)
        except ValueError as exc:
            return f"invalid Host header: {exc}"
        if self._allowed(name, port or 80, ports):
            return None
        return (
            f"Host {host!r} is not a name of this lab (localhost, 127.0.0.1, [::1], the address it is "
            "bound to, on its own ports): refused against DNS rebinding. To reach the lab under this "
            f"name, start it with --allowed-host {host}"
        )

    def origin_refusal(self, origin: str, ports: Iterable[int]) -> str | None:
        """Why a write or websocket from a page of this ``Origin`` is refused, or None if it is the lab's own."""
        ports = list(ports)
        scheme, sep, rest = origin.strip().lower().partition("://")
        try:
            if not sep or scheme not in ("http", "https"):
                raise ValueError(origin)
            name, port = split_host(rest)
        except ValueError:
            name, port = "", None
        default = 443 if scheme == "https" else 80
        if name and (
            (scheme == "http" and self._own_name(name) and (port or default) in ports)
            or (name, None) in self.extra
            or (name, port or default) in self.extra
        ):
            return None
        return (
            f"Origin {origin!r} is not this lab's own page: a change sent by another web site is "
            f"refused (cross-site request forgery). The lab's own origins: {', '.join(self.own_origins(ports))}; "
            "scripts send no Origin and pass"
        )
