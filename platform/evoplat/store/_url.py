"""Database URLs: the default, the environment variable, and masking passwords."""

from __future__ import annotations

import os

from sqlalchemy.engine import make_url
from sqlalchemy.exc import ArgumentError

from evoplat.errors import InputError

DEFAULT_URL = "sqlite:///evoplat.db"
"""Where results go without ``--db`` or ``EVOPLAT_DB``: a SQLite file in the working directory."""

ENV_VAR = "EVOPLAT_DB"


def resolve_url(db: str | None) -> str:
    """``db``, else ``$EVOPLAT_DB``, else :data:`DEFAULT_URL`. A bare path means a SQLite file."""
    url = db or os.environ.get(ENV_VAR) or DEFAULT_URL
    if "://" not in url:
        url = "sqlite:///" + url
    try:
        parsed = make_url(url)
    except ArgumentError:
        raise InputError(f"--db: not a database URL: {mask_url(url)}") from None
    backend = parsed.get_backend_name()
    if backend not in ("sqlite", "postgresql"):
        raise InputError(
            f"--db: unsupported database {backend!r} in {mask_url(url)} "
            "(use sqlite:///FILE or postgresql+psycopg://USER@HOST/DB)"
        )
    if backend == "postgresql" and parsed.drivername == "postgresql":
        # psycopg 3 is the driver evoplat installs; plain postgresql:// would ask for psycopg2.
        url = parsed.set(drivername="postgresql+psycopg").render_as_string(hide_password=False)
    return url


def mask_url(url: str) -> str:
    """The URL with its password replaced by ``***`` (safe to print or log)."""
    try:
        return make_url(url).render_as_string(hide_password=True)
    except ArgumentError:
        # Not parseable: hide anything between "://user:" and "@".
        head, sep, tail = url.partition("://")
        if sep and "@" in tail:
            cred, _, rest = tail.rpartition("@")
            user = cred.split(":", 1)[0]
            return f"{head}://{user}:***@{rest}"
        return url


def sqlite_path(url: str) -> str | None:
    """The file of a SQLite URL (``None`` for other databases or in-memory SQLite)."""
    parsed = make_url(url)
    if parsed.get_backend_name() != "sqlite" or parsed.database in (None, "", ":memory:"):
        return None
    return parsed.database
