"""The run database: the store contract and its SQLAlchemy implementation (SQLite, Postgres).

Only this package (and ``migrations/env.py``) imports SQLAlchemy and Alembic.
"""

from __future__ import annotations

from evoplat.records import dumps
from evoplat.store._contract import (
    TABLE_COLUMNS,
    FrontRow,
    GenerationRow,
    PopulationRow,
    Store,
    StoreReader,
    TableName,
)
from evoplat.store._schema import SchemaState, mismatch_message
from evoplat.store._sql import SqlStore, open_store
from evoplat.store._tables import loads
from evoplat.store._url import (
    DEFAULT_URL,
    ENV_VAR,
    mask_secrets,
    mask_url,
    resolve_url,
    sqlite_path,
)

__all__ = [
    "DEFAULT_URL",
    "ENV_VAR",
    "TABLE_COLUMNS",
    "FrontRow",
    "GenerationRow",
    "PopulationRow",
    "SchemaState",
    "SqlStore",
    "Store",
    "StoreReader",
    "TableName",
    "dumps",
    "loads",
    "mask_secrets",
    "mask_url",
    "mismatch_message",
    "open_store",
    "resolve_url",
    "sqlite_path",
]
