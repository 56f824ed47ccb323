"""The run database: the store contract and its SQLAlchemy implementation (SQLite, Postgres).

Only this package (and ``migrations/env.py``) imports SQLAlchemy and Alembic. Importing the
package does not: the SQL store (:class:`SqlStore`, :func:`open_store`) is imported on first
use, so that :func:`read_listing` (``evoplat status``) reads a database with its driver alone.
"""

from __future__ import annotations

import importlib
import typing

from evoplat.records import dumps
from evoplat.store._contract import (
    TABLE_COLUMNS,
    DeletedRows,
    FrontRow,
    GenerationRow,
    PopulationRow,
    StatusTotals,
    Store,
    StoreReader,
    TableName,
)
from evoplat.store._listing import Listing, read_listing
from evoplat.store._revision import SchemaState, mismatch_message
from evoplat.store._rows import MAX_ROW_ID, is_row_id, loads
from evoplat.store._url import (
    DEFAULT_URL,
    ENV_VAR,
    mask_secrets,
    mask_url,
    resolve_url,
    sqlite_path,
)

# (typing.TYPE_CHECKING, not a name of its own: this package's names are its __all__.)
if typing.TYPE_CHECKING:
    from evoplat.store._sql import SqlStore, open_store

__all__ = [
    "DEFAULT_URL",
    "ENV_VAR",
    "MAX_ROW_ID",
    "TABLE_COLUMNS",
    "DeletedRows",
    "FrontRow",
    "GenerationRow",
    "Listing",
    "PopulationRow",
    "SchemaState",
    "SqlStore",
    "StatusTotals",
    "Store",
    "StoreReader",
    "TableName",
    "dumps",
    "is_row_id",
    "loads",
    "mask_secrets",
    "mask_url",
    "mismatch_message",
    "open_store",
    "read_listing",
    "resolve_url",
    "sqlite_path",
]

_SQL_STORE = ("SqlStore", "open_store")

if not typing.TYPE_CHECKING:

    def __getattr__(name: str) -> object:
        """The SQL store's names, imported (with SQLAlchemy) on first use."""
        if name in _SQL_STORE:
            value = getattr(importlib.import_module("evoplat.store._sql"), name)
            globals()[name] = value
            return value
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
