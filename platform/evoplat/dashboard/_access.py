"""Who may use the dashboard: anyone on this machine when it listens on loopback only (and
asks for it by a loopback name, not a name a web page chose); on any other address, only
requests that carry its token (as Jupyter does)."""

from __future__ import annotations

import hmac
import ipaddress
import secrets
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any
from urllib.parse import parse_qs

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

COOKIE = "evoplat_dashboard_token"
"""The token cookie's name when :class:`TokenRequired` is not given one; the command names it
by its port (:func:`cookie_name`)."""


def cookie_name(port: int) -> str:
    """The token cookie of the dashboard on ``port``: a browser sends a host's cookies to every
    port of it, so that dashboards on two ports would otherwise overwrite each other's."""
    return f"evoplat-token-{port}"


def is_loopback(host: str) -> bool:
    """Whether ``host`` is this machine's loopback only (``localhost``, 127.0.0.0/8, ::1)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def new_token() -> str:
    """A fresh random access token."""
    return secrets.token_urlsafe(24)


class TokenRequired:
    """ASGI middleware: a request passes only with the token, given as ``?token=`` (which
    also sets a cookie, so that the page's own requests carry it), as that cookie, or as
    ``Authorization: Bearer``; any other gets 401 and nothing else."""

    def __init__(self, app: ASGIApp, token: str, *, cookie: str = COOKIE):
        self.app, self.token, self.cookie = app, token, cookie

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        given, from_query = self._given(scope)
        if given is None or not hmac.compare_digest(given.encode(), self.token.encode()):
            await _unauthorized(send)
            return
        if not from_query:
            await self.app(scope, receive, send)
            return

        async def with_cookie(message: Message) -> None:
            if message["type"] == "http.response.start":
                cookie = f"{self.cookie}={self.token}; Path=/; HttpOnly; SameSite=Strict"
                message["headers"] = [*message.get("headers", []), (b"set-cookie", cookie.encode())]
            await send(message)

        await self.app(scope, receive, with_cookie)

    def _given(self, scope: Scope) -> tuple[str | None, bool]:
        query = parse_qs(scope.get("query_string", b"").decode("latin-1"))
        if "token" in query:
            return query["token"][0], True
        for name, value in scope.get("headers", []):
            if name == b"authorization":
                scheme, _, credentials = value.decode("latin-1").partition(" ")
                if scheme.lower() == "bearer":
                    return credentials.strip(), False
            if name == b"cookie":
                for pair in value.decode("latin-1").split(";"):
                    key, _, given = pair.strip().partition("=")
                    if key == self.cookie:
                        return given, False
        return None, False


async def _unauthorized(send: Send) -> None:
    body = b"401: this dashboard needs its access token (open the address it printed)\n"
    await _refuse(send, 401, body, [(b"www-authenticate", b"Bearer")])


async def _refuse(
    send: Send, status: int, body: bytes, headers: list[tuple[bytes, bytes]] | None = None
) -> None:
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"text/plain; charset=utf-8"),
                (b"content-length", str(len(body)).encode()),
                *(headers or []),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


def served_names(address: str) -> frozenset[str]:
    """The host names (without port) by which a dashboard listening on loopback ``address``
    may be asked for: ``localhost``, the loopback addresses, and ``address`` itself."""
    return frozenset({"localhost", "127.0.0.1", "[::1]", _bracketed(address.lower())})


def _bracketed(address: str) -> str:
    return f"[{address}]" if ":" in address else address


def _host_name(host: str) -> str | None:
    """The name part of a Host header (``name``, ``name:port``, ``[v6]``, ``[v6]:port``), or
    ``None`` for a malformed one."""
    if host.startswith("["):
        address, bracket, port = host[1:].partition("]")
        if not bracket or not _is_port(port):
            return None
        try:
            return f"[{ipaddress.IPv6Address(address).compressed}]"
        except ValueError:
            return None
    name = host.partition(":")[0]
    return name if _is_port(host[len(name) :]) else None


def _is_port(text: str) -> bool:
    """Whether ``text`` is what may follow a host name: nothing, or ``:`` and a port."""
    digits = text.removeprefix(":")
    return text == "" or (text != digits and digits.isascii() and digits.isdigit())


class HostAllowed:
    """ASGI middleware for a dashboard on loopback: a request passes only when its Host header
    names one of ``names`` (any port: an SSH tunnel may forward another), so that a web page
    whose own host name resolves to 127.0.0.1 (DNS rebinding) cannot read the dashboard; any
    other gets 403 and nothing else, before any work is done."""

    def __init__(self, app: ASGIApp, names: frozenset[str]):
        self.app, self.names = app, names

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        hosts = [v for k, v in scope.get("headers", []) if k == b"host"]
        name = _host_name(hosts[0].decode("latin-1").lower()) if len(hosts) == 1 else None
        if name in self.names:
            await self.app(scope, receive, send)
            return
        await _refuse(
            send, 403, b"403: this dashboard answers only to its loopback address or localhost\n"
        )
