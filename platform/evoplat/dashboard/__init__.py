"""``evoplat dashboard``: the report, live, as a local web app (Starlette on uvicorn).

It only reads: the store is opened read-only (SQLite ``mode=ro``, Postgres read-only
transactions), it never takes a lease, and each answer is one short snapshot, so drivers
writing beside it are never blocked. It listens on 127.0.0.1 unless told otherwise; on any
other address every request needs its access token.
"""

from __future__ import annotations

from evoplat.dashboard._access import (
    HostAllowed,
    TokenRequired,
    cookie_name,
    is_loopback,
    new_token,
    served_names,
)
from evoplat.dashboard._app import create_app
from evoplat.dashboard._source import DatabaseReplacedError, Watched

__all__ = [
    "DatabaseReplacedError",
    "HostAllowed",
    "TokenRequired",
    "Watched",
    "cookie_name",
    "create_app",
    "is_loopback",
    "new_token",
    "served_names",
]
