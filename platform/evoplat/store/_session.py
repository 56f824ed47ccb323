"""Sessions with a run database, importing no SQLAlchemy: what the SQL store's connections
(:mod:`._database`) and the listing reader (:mod:`._listing`) share - how a Postgres session
is named and how long a connection is waited for, the warning about a host clock far from the
server's, and trying again when a Postgres connection is lost."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import TypeVar

from evoplat.errors import DatabaseUnavailableError
from evoplat.store._errors import session_ended_by_server

# The store's connections have always logged as _database; its messages keep that name.
log = logging.getLogger("evoplat.store._database")

_T = TypeVar("_T")

RETRY_SECONDS = 60.0
"""How long a Postgres store keeps trying an operation whose connection was lost (a
terminated session, a restarting server) before it gives up with the database error."""

CONNECT_TIMEOUT = 10
"""Seconds a Postgres connection is waited for (libpq's ``connect_timeout``)."""

_SESSION_PREFIX = "evoplat "
"""Postgres ``application_name`` of evoplat's sessions: this prefix and the process's tag."""


def session_name(tag: str) -> str:
    """The ``application_name`` of the sessions of the process ``tag`` (at most 63 bytes)."""
    return (_SESSION_PREFIX + tag).encode()[:63].decode(errors="ignore")


_CLOCK_SKEW_WARNING = 5.0
"""Seconds by which this host's clock may differ from the database server's unremarked."""


def check_clock_skew(server_now: float) -> None:
    """Warn when this host's clock is far from the database server's (``server_now``)."""
    skew = time.time() - server_now
    if abs(skew) > _CLOCK_SKEW_WARNING:
        log.warning(
            "this host's clock is %.0f s %s the database server's; leases are judged "
            "by the server's clock, but times shown from this host are off",
            abs(skew),
            "ahead of" if skew > 0 else "behind",
        )


def retry_lost(operation: Callable[[], _T], *, reached: Callable[[], bool], seconds: float) -> _T:
    """``operation()``, run again while it raises :class:`DatabaseUnavailableError` because
    its Postgres session was lost, with growing pauses, for up to ``seconds``.

    A server that was never reached (``reached()`` is false and the error does not say that
    a server ended the session) is not waited for: a wrong URL fails at once. The operation
    must be safe to repeat when its first commit landed unseen.
    """
    deadline = time.monotonic() + seconds
    pause = 0.05
    while True:
        try:
            return operation()
        except DatabaseUnavailableError as exc:
            if not (reached() or session_ended_by_server(exc)) or (
                time.monotonic() + pause > deadline
            ):
                raise
            log.warning("%s; trying again in %.2f s", exc, pause)
        time.sleep(pause)
        pause = min(2 * pause, 2.0)
