"""Database URLs: the default, the environment variable, and masking passwords.

SQLAlchemy parses URLs here, imported by the functions that parse one: masking a password and
:func:`plain_url` need none, so that the listing reader (``evoplat status``) starts without it.
"""

from __future__ import annotations

import contextlib
import os
import re
from dataclasses import dataclass, field
from typing import TYPE_CHECKING
from urllib.parse import parse_qsl, quote, quote_plus

from evoplat.errors import InputError

if TYPE_CHECKING:
    from sqlalchemy.engine import URL

DEFAULT_URL = "sqlite:///evoplat.db"
"""Where results go without ``--db`` or ``EVOPLAT_DB``: a SQLite file in the working directory."""

ENV_VAR = "EVOPLAT_DB"

_DRIVERS = {"sqlite": ("pysqlite",), "postgresql": ("psycopg",)}
"""The drivers evoplat installs, per database (the first is the default)."""

_SECRET_QUERY_KEYS = ("password", "sslpassword")
"""libpq connection parameters that carry secrets when given in the URL's query string."""

_SECRET_QUERY = re.compile(
    "([?&](?:" + "|".join(_SECRET_QUERY_KEYS) + r")=)[^&\s]*", flags=re.IGNORECASE
)

_USAGE = "use sqlite:///FILE or postgresql+psycopg://USER@HOST/DB"


def _parse(url: str) -> URL:
    """``make_url``, with every parse failure as one :class:`InputError`."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        return make_url(url)
    except (ArgumentError, ValueError) as exc:
        # ValueError: e.g. a port that is not a number ("invalid literal for int()").
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(
            f"--db: not a database URL: {mask_url(url)} ({reason}; {_USAGE})"
        ) from None


def resolve_url(db: str | None) -> str:
    """``db``, else ``$EVOPLAT_DB``, else :data:`DEFAULT_URL`. A bare path means a SQLite file.

    Raises:
        InputError: not a URL, a database or driver evoplat does not support, or an in-memory
            SQLite database (which would keep nothing).
    """
    url = db or os.environ.get(ENV_VAR) or DEFAULT_URL
    if "://" not in url:
        url = "sqlite:///" + url
    if url.partition("://")[2].count("@") > 1:
        # SQLAlchemy would take part of the password for the host, and say so in its errors.
        raise InputError(
            f"--db: {mask_url(url)} looks malformed: more than one @ (percent-encode an @ in "
            "a user name, password or query value as %40)"
        )
    scheme, sep, rest = url.partition("://")
    if scheme == "postgres" or scheme.startswith("postgres+"):
        # Heroku's, libpq's and many tools' spelling of postgresql:// (SQLAlchemy refuses it).
        url = "postgresql" + scheme.removeprefix("postgres") + sep + rest
    parsed = _parse(url)
    backend = parsed.get_backend_name()
    if backend not in _DRIVERS:
        raise InputError(f"--db: unsupported database {backend!r} in {mask_url(url)} ({_USAGE})")
    driver = parsed.get_driver_name()
    if "+" in parsed.drivername and driver not in _DRIVERS[backend]:
        raise InputError(
            f"--db: unsupported driver {driver!r} in {mask_url(url)} (evoplat installs "
            f"{backend}+{_DRIVERS[backend][0]}; {_USAGE})"
        )
    if backend == "sqlite" and "?" in url.partition("://")[2]:
        # SQLAlchemy would take what follows for its own options (a file named "run?1.db"
        # becomes "run"), warn about the ones it does not know, and still open read-write.
        query = url.partition("?")[2]
        raise InputError(
            f"--db {mask_url(url)}: evoplat takes no query string in a SQLite path or URL "
            f"(?{query}); give FILE or sqlite:///FILE (the reading commands open it read-only "
            "by themselves; write a ? in a file name as %3F)"
        )
    if backend == "sqlite" and parsed.database in (None, "", ":memory:"):
        raise InputError(
            f"--db: {url} is an in-memory database, which keeps nothing; give a file "
            "(e.g. sqlite:///evoplat.db)"
        )
    if backend == "postgresql" and parsed.drivername == "postgresql":
        # psycopg 3 is the driver evoplat installs; plain postgresql:// would ask for psycopg2.
        url = parsed.set(drivername="postgresql+psycopg").render_as_string(hide_password=False)
    return url


def _authority(url: str) -> str:
    """What comes after ``scheme://`` and before the query string."""
    return url.partition("://")[2].split("?", 1)[0]


def _credentials_end(url: str) -> int | None:
    """Where ``USER:PASSWORD`` ends in ``url`` (the index of the ``@`` after it), taking
    everything up to the *last* ``@`` before the query: a password with an unencoded ``@``
    must not be cut at its first one."""
    head, sep, tail = url.partition("://")
    if not sep:
        return None
    at = _authority(url).rfind("@")
    if at < 0:
        at = tail.find("@")  # e.g. an unencoded "?" in the password hides the "@" behind it
    if at < 0 or ":" not in tail[:at] or "/" in tail[:at].split(":", 1)[0]:
        return None  # no password (a user name has no "/": sqlite:///a:b@c.db is a path)
    return len(head) + len(sep) + at


def mask_url(url: str) -> str:
    """The URL as given with its password replaced by ``***`` (safe to print or log):
    everything between ``USER:`` and the last ``@`` before the host, and a ``password`` (or
    ``sslpassword``) in the query string. Works on malformed URLs too."""
    end = _credentials_end(url)
    masked = url
    if end is not None:
        start = url.index("://") + 3
        user = url[start:end].split(":", 1)[0]
        masked = f"{url[:start]}{user}:***{url[end:]}"
    return _SECRET_QUERY.sub(r"\1***", masked)


_URL_CREDENTIALS = re.compile(r"(\b[a-zA-Z][\w+.-]*://[^:/@\s]*:)\S*@")


def mask_secrets(text: str, url: str | None = None) -> str:
    """``text`` with the password of ``url`` (as given, or percent-decoded), the password of
    every URL in it and every ``password=`` query value replaced by ``***``: for messages
    that quote something evoplat did not write itself, such as a driver's error text."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    secrets: set[str] = set()
    if url:
        end = _credentials_end(url)
        if end is not None:
            given = url[url.index("://") + 3 : end].split(":", 1)[1]
            secrets.add(given)
            if given.count("@") == 0:  # well formed: the driver may quote it decoded
                with contextlib.suppress(ArgumentError, ValueError):
                    password = make_url(url).password
                    if password:
                        secrets |= {str(password), quote(str(password), safe="")}
                        secrets.add(quote_plus(str(password)))
    for secret in sorted(filter(None, secrets), key=len, reverse=True):
        text = text.replace(secret, "***")
    text = _URL_CREDENTIALS.sub(r"\1***@", text)
    return _SECRET_QUERY.sub(r"\1***", text)


def sqlite_path(url: str) -> str | None:
    """The file of a SQLite URL (``None`` for other databases or in-memory SQLite)."""
    from sqlalchemy.engine import make_url

    parsed = make_url(url)
    if parsed.get_backend_name() != "sqlite" or parsed.database in (None, "", ":memory:"):
        return None
    return parsed.database


@dataclass(frozen=True)
class PlainUrl:
    """A database URL taken apart without SQLAlchemy (see :func:`plain_url`).

    Attributes:
        url: what :func:`resolve_url` gives for it.
        sqlite_path: SQLite: the file (what :func:`sqlite_path` gives); ``None`` for Postgres.
        connect_args: Postgres: the keyword arguments of ``psycopg.connect``, as SQLAlchemy's
            psycopg dialect makes them from the URL (host, port, user, password, dbname, then
            the query's parameters).
    """

    url: str
    sqlite_path: str | None = None
    connect_args: dict[str, str | int] = field(default_factory=dict)


_PLAIN = "[A-Za-z0-9_.~-]"
"""What ``urllib.parse.quote`` leaves alone: a part made of these reads the same before and
after SQLAlchemy's unquoting and rendering."""

_PLAIN_POSTGRES = re.compile(
    rf"(?:(?P<user>{_PLAIN}+)(?::(?P<password>{_PLAIN}*))?@)?"
    rf"(?P<host>{_PLAIN}*)(?::(?P<port>[1-9][0-9]{{0,4}}))?"
    rf"(?:/(?P<database>{_PLAIN}*))?"
    r"(?:\?(?P<query>[A-Za-z0-9_.~%=&-]*))?"
)
"""What follows ``postgresql://`` in a plain URL (tests/store/test_listing.py checks that
:func:`resolve_url` and SQLAlchemy read each such URL as :func:`plain_url` does)."""


def plain_url(db: str | None) -> PlainUrl | None:
    """:func:`resolve_url`'s URL for ``db``, and what a driver connects with, for the URLs
    that need no SQLAlchemy to take apart; ``None`` for any other, which
    :func:`resolve_url` judges.

    Plain are: a SQLite file (a path, or ``sqlite:///PATH``) whose path holds no ``?``,
    ``%`` or ``@``; a Postgres URL whose user, password, host and database hold only letters,
    digits and ``_.~-``, with a query string (of such characters and ``%XX``, and neither
    ``host`` nor ``port`` nor a parameter given twice) only when the psycopg driver is named.
    """
    url = db or os.environ.get(ENV_VAR) or DEFAULT_URL
    if "://" not in url:
        url = "sqlite:///" + url
    scheme, _, rest = url.partition("://")
    if scheme in ("sqlite", "sqlite+pysqlite"):
        path = rest[1:]
        if not rest.startswith("/") or path in ("", ":memory:") or any(c in path for c in "?%@"):
            return None
        return PlainUrl(url, sqlite_path=path)
    if scheme not in ("postgresql", "postgresql+psycopg", "postgres", "postgres+psycopg"):
        return None
    found = _PLAIN_POSTGRES.fullmatch(rest)
    if found is None or (found["query"] is not None and "+" not in scheme):
        return None  # (resolve_url renders a URL without a driver again, query and all)
    query = parse_qsl(found["query"] or "")  # as SQLAlchemy reads it
    names = [name for name, _value in query]
    if len(set(names)) < len(names) or {"host", "port"} & set(names):
        return None  # SQLAlchemy makes lists of these, or several hosts
    args: dict[str, str | int] = {
        name: value
        for name, value in (
            ("host", found["host"]),
            ("port", int(found["port"] or 0)),
            ("user", found["user"]),
            ("password", found["password"]),
            ("dbname", found["database"]),
        )
        if value  # SQLAlchemy leaves out what is empty
    }
    return PlainUrl("postgresql+psycopg://" + rest, connect_args=args | dict(query))
