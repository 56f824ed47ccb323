"""Database errors in one line, and telling a lost connection from a server that is not there."""

from __future__ import annotations

_ENDED_BY_SERVER = {"57P01", "57P02", "57P03"}
"""Postgres SQLSTATEs of a session the server ended or would not start: admin_shutdown
(``pg_terminate_backend``, a fast shutdown), crash_shutdown, cannot_connect_now (starting up)."""


def session_ended_by_server(exc: BaseException) -> bool:
    """Whether ``exc`` (or what caused it) says that a server answered and then ended (or
    would not yet start) the session, rather than that no server answers at the address."""
    seen: BaseException | None = exc
    while seen is not None:
        for error in (seen, getattr(seen, "orig", None)):
            if getattr(error, "sqlstate", None) in _ENDED_BY_SERVER:
                return True
            if error is not None and "server closed the connection" in str(error):
                return True
        seen = seen.__cause__
    return False


def first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
