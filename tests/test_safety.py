"""Guarantee 8: nothing unsafe.

(a) No pickle is ever loaded: no source file of the platform, the workers or the migrations
    imports a pickle-like module or calls a pickle-like loader (an ast scan), and reading a
    database does not unpickle anything (checked at run time too).
(b) SQL is only ever built with bound parameters: every SQL string given to ``execute()``,
    ``executemany()``, ``exec_driver_sql()`` or ``text()`` is a constant, or is built only from
    module-level constants (an ast scan that follows names, attributes, subscripts and calls
    back to where their values come from). Identifiers taken from fixed tuples and the few
    places that put something else into SQL text are listed below, each with the reason it is
    safe; anything new fails the test.
(c) Passwords in database URLs never reach stdout, stderr or a log record, for every command,
    succeeding or failing, quiet or with ``-v``/``-vv``, and are not stored in the database.
"""

from __future__ import annotations

import ast
import json
import logging
import os
import pickle
import shlex
import shutil
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import sqlalchemy as sa
from typer.testing import CliRunner

from evoplat.cli import app

from conftest import ROOT, write_job
from sample_jobs import TINY_JOB

SOURCES = sorted(
    p
    for root in ("platform", "workers", "migrations")
    for p in (ROOT / root).rglob("*.py")
    if "__pycache__" not in p.parts
)


def rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def parse(path: Path) -> ast.Module:
    return ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def test_the_scans_see_the_sources() -> None:
    names = {rel(p) for p in SOURCES}
    assert "platform/evoplat/store/_sql.py" in names
    assert "migrations/versions/0001_initial.py" in names
    assert any(n.startswith("workers/evoplat_workers/") for n in names)


# -- (a) pickle ------------------------------------------------------------------------------

PICKLE_MODULES = {"pickle", "_pickle", "cPickle", "dill", "cloudpickle", "shelve", "marshal"}
PICKLE_MODULES |= {"joblib", "jsonpickle", "pickletools"}
SAFE_LOADERS = {"json", "tomllib"}
"""Modules whose ``load``/``loads`` parse data only."""
PICKLE_NAMES = {"Unpickler", "read_pickle", "from_pickle", "unpickle"}


def pickle_uses(tree: ast.Module) -> list[str]:
    own = {  # names defined by evoplat itself (scanned on their own)
        n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))
    } | {
        a.asname or a.name
        for n in ast.walk(tree)
        if isinstance(n, ast.ImportFrom) and (n.module or "").split(".")[0] in ("evoplat", "")
        for a in n.names
    }
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [
                f"import {a.name}" for a in node.names if a.name.split(".")[0] in PICKLE_MODULES
            ]
        elif isinstance(node, ast.ImportFrom):
            if node.module and node.module.split(".")[0] in PICKLE_MODULES:
                found.append(f"from {node.module} import ...")
            found += [f"import {a.name}" for a in node.names if a.name in PICKLE_MODULES]
        elif isinstance(node, ast.Call):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if name in PICKLE_NAMES:
                found.append(f"call {ast.unparse(func)}")
            if name in ("load", "loads"):
                if isinstance(func, ast.Attribute):
                    receiver = func.value
                    if not (isinstance(receiver, ast.Name) and receiver.id in SAFE_LOADERS):
                        found.append(f"call {ast.unparse(func)}() (not json or tomllib)")
                elif name not in own:
                    found.append(f"call {name}() (not defined in evoplat)")
            if name in ("import_module", "__import__") and node.args:
                arg = node.args[0]
                if isinstance(arg, ast.Constant) and str(arg.value).split(".")[0] in PICKLE_MODULES:
                    found.append(f"dynamic import of {arg.value}")
            for kw in node.keywords:
                if kw.arg == "allow_pickle":
                    found.append(f"{ast.unparse(func)}(allow_pickle=...)")
        elif isinstance(node, ast.Name) and node.id in PICKLE_NAMES:
            found.append(f"name {node.id}")
    return found


def test_no_source_imports_pickle_or_calls_a_pickle_loader() -> None:
    found = {rel(p): uses for p in SOURCES if (uses := pickle_uses(parse(p)))}
    assert found == {}


def test_the_pickle_scan_finds_what_it_looks_for() -> None:
    code = """
import pickle
import numpy as np
from cloudpickle import loads
from dill import *
def f(blob, path):
    pickle.loads(blob)
    np.load(path, allow_pickle=True)
    __import__("shelve")
    return json.loads(blob), tomllib.loads(blob)
"""
    found = pickle_uses(ast.parse(code))
    assert found == [
        "import pickle",
        "from cloudpickle import ...",
        "from dill import ...",
        "call pickle.loads() (not json or tomllib)",
        "call np.load() (not json or tomllib)",
        "np.load(allow_pickle=...)",
        "dynamic import of shelve",
    ], found


def test_reading_a_database_never_unpickles(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Run, show, export and resume with every pickle loader made to fail loudly."""
    runner = CliRunner()
    job = write_job(tmp_path, TINY_JOB, "tiny.toml")
    db = str(tmp_path / "runs.db")
    assert runner.invoke(app, ["run", str(job), "--db", db, "--inline", "-q"]).exit_code == 0
    calls: list[str] = []

    def refuse(name: str) -> object:
        def loader(*_args: object, **_kwargs: object) -> None:
            calls.append(name)
            raise AssertionError(f"pickle.{name} was called")

        return loader

    for name in ("loads", "load", "Unpickler"):
        monkeypatch.setattr(pickle, name, refuse(name))
    for args in (
        ["status", "--json"],
        ["show", "1", "--json"],
        ["export", "tiny", "--out", str(tmp_path / "out")],
        ["resume", "--inline", "-q"],
        ["run", str(job), "--inline", "-q", "--set", "experiment.generations=3", "--name", "t3"],
    ):
        result = runner.invoke(app, [*args, "--db", db])
        assert result.exit_code == 0, (args, result.stderr, result.exception)
    assert calls == []


# -- (b) SQL is built with bound parameters ---------------------------------------------------

SQL_METHODS = {"execute", "executemany", "exec_driver_sql", "executescript"}
SQL_FUNCTIONS = {"text"}
CORE = {"select", "update", "insert", "delete", "text", "bindparam", "and_", "or_", "func"}
"""SQLAlchemy Core builders: their values are bound parameters (``text()`` is scanned at its
own call)."""
STRING_METHODS = {
    "join",
    "format",
    "strip",
    "rstrip",
    "lstrip",
    "split",
    "rsplit",
    "partition",
    "removesuffix",
    "removeprefix",
    "replace",
    "lower",
    "upper",
}
PURE = {"re.sub", "re.subn", "str", "dict", "tuple", "list", "cast"}
"""Calls whose result is made only of their arguments."""


@dataclass(frozen=True)
class Value:
    """Where a value that may end up in SQL text comes from.

    ``taints``: (kind, source) pairs - ``identifier`` for an element of a module-level constant
    collection put into SQL text, ``runtime`` for anything else that is not a constant.
    ``element``: the value is an element of such a collection (a constant, but which one is
    decided at run time). ``core``: a SQLAlchemy Core construct, not text.
    """

    taints: frozenset[tuple[str, str]] = frozenset()
    element: bool = False
    core: bool = False

    def __or__(self, other: Value) -> Value:
        return Value(
            self.taints | other.taints, self.element or other.element, self.core or other.core
        )


SAFE = Value()
CORE_VALUE = Value(core=True)
"""A SQLAlchemy Core construct: whatever Python values it holds are bound parameters."""


def runtime(node: ast.AST, why: str = "") -> Value:
    return Value(frozenset({("runtime", why or ast.unparse(node))}))


@dataclass
class Scope:
    """A function (or the module) and what its names are bound to."""

    node: ast.AST
    qualname: str
    parent: Scope | None
    cls: ast.ClassDef | None = None
    bindings: dict[str, list[tuple[str, ast.AST]]] = field(default_factory=dict)
    params: set[str] = field(default_factory=set)


def _targets(target: ast.AST) -> Iterator[str]:
    if isinstance(target, ast.Name):
        yield target.id
    elif isinstance(target, (ast.Tuple, ast.List)):
        for elt in target.elts:
            yield from _targets(elt)
    elif isinstance(target, ast.Starred):
        yield from _targets(target.value)


def _own_nodes(node: ast.AST) -> Iterator[ast.AST]:
    """The nodes of a function or module, not those of functions or classes inside it."""
    for child in ast.iter_child_nodes(node):
        if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Lambda)):
            continue
        yield child
        yield from _own_nodes(child)


def _bind(scope: Scope) -> None:
    if isinstance(scope.node, (ast.FunctionDef, ast.AsyncFunctionDef)):
        a = scope.node.args
        scope.params = {x.arg for x in [*a.posonlyargs, *a.args, *a.kwonlyargs]}
        scope.params |= {x.arg for x in (a.vararg, a.kwarg) if x is not None}
    for node in _own_nodes(scope.node):
        if isinstance(node, ast.Assign):
            for target in node.targets:
                for name in _targets(target):
                    scope.bindings.setdefault(name, []).append(("value", node.value))
        elif isinstance(node, (ast.AnnAssign, ast.AugAssign)) and node.value is not None:
            for name in _targets(node.target):
                scope.bindings.setdefault(name, []).append(("value", node.value))
        elif isinstance(node, (ast.For, ast.AsyncFor, ast.comprehension)):
            for name in _targets(node.target):
                scope.bindings.setdefault(name, []).append(("element", node.iter))
        elif isinstance(node, ast.withitem) and node.optional_vars is not None:
            for name in _targets(node.optional_vars):
                scope.bindings.setdefault(name, []).append(("value", node.context_expr))
        elif isinstance(node, ast.NamedExpr):
            scope.bindings.setdefault(node.target.id, []).append(("value", node.value))


class SqlScan:
    """Finds every SQL call site in a module and where the SQL text of each comes from."""

    def __init__(self, tree: ast.Module):
        self.tree = tree
        self.module = Scope(tree, "<module>", None)
        _bind(self.module)
        self.scopes: dict[ast.AST, Scope] = {tree: self.module}
        self.functions: dict[str, ast.FunctionDef] = {}
        self.classes: dict[str, ast.ClassDef] = {}
        self._index(tree, self.module, None)
        self._active: set[tuple[int, str]] = set()
        self._partial: dict[tuple[int, str], Value] = {}
        imports = [n for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom))]
        self.text_names = {
            a.asname or a.name
            for n in imports
            if isinstance(n, ast.ImportFrom) and (n.module or "").startswith("sqlalchemy")
            for a in n.names
            if a.name in SQL_FUNCTIONS
        }
        self.sqlalchemy_names = {
            a.asname or a.name
            for n in imports
            if isinstance(n, ast.Import)
            for a in n.names
            if a.name == "sqlalchemy"
        }
        self.tables = {
            name
            for name, values in self.module.bindings.items()
            if any("__table__" in ast.unparse(v) for _, v in values)
        } | {  # the store's module of table handles (its attributes are Tables)
            a.asname or a.name
            for n in imports
            if isinstance(n, ast.ImportFrom) and n.module == "evoplat.store"
            for a in n.names
            if a.name == "_tables"
        }

    def _index(self, node: ast.AST, scope: Scope, cls: ast.ClassDef | None) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.ClassDef):
                if scope is self.module:
                    self.classes[child.name] = child
                self._index(child, scope, child)
            elif isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                prefix = "" if scope is self.module else scope.qualname + "."
                owner = f"{cls.name}." if cls is not None and scope.cls is not cls else ""
                inner = Scope(child, f"{prefix}{owner}{child.name}", scope, cls)
                _bind(inner)
                self.scopes[child] = inner
                if scope is self.module and cls is None:
                    self.functions[child.name] = child  # type: ignore[assignment]
                self._index(child, inner, cls)
            else:
                self._index(child, scope, cls)

    # -- the call sites ----------------------------------------------------------------

    def sites(self) -> Iterator[tuple[Scope, ast.Call, ast.AST]]:
        for scope in self.scopes.values():
            for node in _own_nodes(scope.node):
                if not isinstance(node, ast.Call) or not node.args:
                    continue
                func = node.func
                if isinstance(func, ast.Attribute) and func.attr in SQL_METHODS:
                    yield scope, node, node.args[0]
                elif isinstance(func, ast.Name) and func.id in self.text_names:
                    yield scope, node, node.args[0]  # text(...) from sqlalchemy
                elif (
                    isinstance(func, ast.Attribute)
                    and func.attr in SQL_FUNCTIONS
                    and isinstance(func.value, ast.Name)
                    and func.value.id in self.sqlalchemy_names
                ):
                    yield scope, node, node.args[0]  # sa.text(...)

    def taints(self) -> set[tuple[str, str, str]]:
        """(function, kind, source) for every non-constant part of every SQL text."""
        found = set()
        for scope, _call, sql in self.sites():
            value = self.value(sql, scope, {})
            found |= {(scope.qualname, kind, source) for kind, source in value.taints}
        return found

    # -- where a value comes from ------------------------------------------------------

    def value(self, node: ast.AST, scope: Scope, args: dict[str, Value]) -> Value:
        if isinstance(node, ast.Constant):
            return SAFE
        if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
            return self._all(node.elts, scope, args, element=False)
        if isinstance(node, ast.Dict):
            return self._all([*filter(None, node.keys), *node.values], scope, args, element=False)
        if isinstance(node, (ast.ListComp, ast.SetComp, ast.GeneratorExp)):
            return self.value(node.elt, scope, args)
        if isinstance(node, ast.DictComp):
            return self.value(node.key, scope, args) | self.value(node.value, scope, args)
        if isinstance(node, ast.IfExp):
            return self.value(node.body, scope, args) | self.value(node.orelse, scope, args)
        if isinstance(node, ast.JoinedStr):
            return self._compose(
                [v.value for v in node.values if isinstance(v, ast.FormattedValue)], scope, args
            )
        if isinstance(node, ast.BinOp):
            return self._compose([node.left, node.right], scope, args)
        if isinstance(node, ast.Starred):
            return self.value(node.value, scope, args)
        if isinstance(node, ast.Name):
            return self._name(node, scope, args)
        if isinstance(node, ast.Attribute):
            return self._attribute(node, scope, args)
        if isinstance(node, ast.Subscript):
            container = self.value(node.value, scope, args)
            return Value(container.taints, element=not container.taints)
        if isinstance(node, ast.Call):
            return self._call(node, scope, args)
        if isinstance(node, (ast.Compare, ast.BoolOp, ast.UnaryOp)):
            return runtime(node)
        return runtime(node)

    def _all(
        self, nodes: list[ast.AST], scope: Scope, args: dict[str, Value], *, element: bool
    ) -> Value:
        out = Value(element=element)
        for n in nodes:
            v = self.value(n, scope, args)
            out = Value(out.taints | v.taints, element)
        return out

    def _compose(self, parts: list[ast.AST], scope: Scope, args: dict[str, Value]) -> Value:
        """Text made of ``parts``: an element of a constant collection is an identifier."""
        taints: set[tuple[str, str]] = set()
        for part in parts:
            v = self.value(part, scope, args)
            taints |= v.taints
            if v.element:
                taints.add(("identifier", ast.unparse(part)))
        return Value(frozenset(taints))

    def _name(self, node: ast.Name, scope: Scope, args: dict[str, Value]) -> Value:
        name = node.id
        if name in args:
            return args[name]
        current: Scope | None = scope
        while current is not None:
            if name in current.bindings:
                key = (id(current.node), name)
                if key in self._partial:
                    # A name built from itself (query = query.where(...)): what its other
                    # assignments gave so far.
                    return self._partial[key]
                self._partial[key] = SAFE
                try:
                    for how, value in current.bindings[name]:
                        v = self.value(value, current, args if current is scope else {})
                        if how == "element":
                            v = Value(v.taints, element=not v.taints)
                        self._partial[key] = self._partial[key] | v
                    return self._partial[key]
                finally:
                    del self._partial[key]
            if name in current.params:
                return runtime(node, f"parameter {name}")
            current = current.parent
        if name in CORE or name in self.tables:
            return CORE_VALUE
        if name in self.functions or name in self.classes:
            return SAFE
        return runtime(node, f"name {name}")

    def _attribute(self, node: ast.Attribute, scope: Scope, args: dict[str, Value]) -> Value:
        if isinstance(node.value, ast.Name) and node.value.id == "self" and scope.cls is not None:
            values = [
                (inner, n.value)
                for inner in self.scopes.values()
                if inner.cls is scope.cls
                for n in _own_nodes(inner.node)
                if isinstance(n, (ast.Assign, ast.AnnAssign)) and n.value is not None
                for t in (n.targets if isinstance(n, ast.Assign) else [n.target])
                if isinstance(t, ast.Attribute)
                and isinstance(t.value, ast.Name)
                and t.value.id == "self"
                and t.attr == node.attr
            ]
            if values:
                key = (id(scope.cls), node.attr)
                if key in self._active:
                    return SAFE
                self._active.add(key)
                try:
                    out = SAFE
                    for inner, value in values:
                        out = out | self.value(value, inner, {})
                    return out
                finally:
                    self._active.discard(key)
            return SAFE if self._is_method(scope.cls, node.attr) else runtime(node)
        root = node
        while isinstance(root, ast.Attribute):
            root = root.value  # type: ignore[assignment]
        if isinstance(root, ast.Name) and root.id in self.tables:
            return CORE_VALUE  # a Table's columns
        return runtime(node)

    def _is_method(self, cls: ast.ClassDef, name: str) -> bool:
        return any(
            isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n.name == name
            for n in cls.body
        )

    def _call(self, node: ast.Call, scope: Scope, args: dict[str, Value]) -> Value:
        func = node.func
        every = [*node.args, *(k.value for k in node.keywords)]
        dotted = ast.unparse(func)
        if isinstance(func, ast.Attribute) and not (
            isinstance(func.value, ast.Name) and func.value.id == "self"
        ):
            receiver = self.value(func.value, scope, args)
            if receiver.core:
                return CORE_VALUE  # query.where(...), table.insert().returning(...)
        if isinstance(func, ast.Attribute) and func.attr in STRING_METHODS:
            # Splitting or stripping a string keeps what it is; what is joined or formatted
            # into it is composed.
            receiver = self.value(func.value, scope, args)
            return receiver | self._compose(every, scope, args)
        if dotted in PURE:
            return self._compose(every[1:] if dotted == "cast" else every, scope, args)
        root: ast.AST = func
        while True:
            if isinstance(root, ast.Attribute):
                root = root.value
            elif isinstance(root, ast.Call):
                root = root.func
            else:
                break
        if isinstance(root, ast.Name) and (
            root.id in CORE or root.id in self.tables or root.id in self.sqlalchemy_names
        ):
            return CORE_VALUE
        if isinstance(func, ast.Name) and func.id in self.functions:
            return self._returns(self.functions[func.id], node, scope, args)
        if (
            isinstance(func, ast.Attribute)
            and isinstance(func.value, ast.Name)
            and func.value.id == "self"
            and scope.cls is not None
        ):
            method = next(
                (
                    n
                    for n in scope.cls.body
                    if isinstance(n, ast.FunctionDef) and n.name == func.attr
                ),
                None,
            )
            if method is not None:
                return self._returns(method, node, scope, args)
        return runtime(node, f"call {dotted}()")

    def _returns(
        self, fn: ast.FunctionDef, call: ast.Call, scope: Scope, args: dict[str, Value]
    ) -> Value:
        key = (id(fn), "<returns>")
        if key in self._active:
            return SAFE
        inner = self.scopes[fn]
        params = [a.arg for a in [*fn.args.posonlyargs, *fn.args.args]]
        if params and params[0] == "self":
            params = params[1:]
        bound = {p: self.value(a, scope, args) for p, a in zip(params, call.args, strict=False)}
        bound |= {k.arg: self.value(k.value, scope, args) for k in call.keywords if k.arg}
        self._active.add(key)
        try:
            out = SAFE
            for n in _own_nodes(fn):
                if isinstance(n, ast.Return) and n.value is not None:
                    out = out | self.value(n.value, inner, bound)
            return out
        finally:
            self._active.discard(key)


ALLOWED: dict[tuple[str, str, str, str], str] = {
    # -- identifiers from fixed tuples -------------------------------------------------------
    (
        "migrations/versions/0002_sqlite_rowid_tables.py",
        "_rebuild",
        "identifier",
        "name",
    ): 'view names from the fixed tuple ("population", "fronts")',
    (
        "migrations/versions/0002_sqlite_rowid_tables.py",
        "_rebuild",
        "identifier",
        "table",
    ): 'table names from the module constant TABLES = ("genomes", "generations")',
    (
        "migrations/versions/0004_bigint_ids.py",
        "_change",
        "identifier",
        "table",
    ): "table names: the keys of the module constant COLUMNS",
    (
        "migrations/versions/0004_bigint_ids.py",
        "_change",
        "identifier",
        "column",
    ): "column names: the values of the module constant COLUMNS, or of SEQUENCES",
    (
        "platform/evoplat/store/_generation_write.py",
        "GenerationWriter._insert_many",
        "identifier",
        "prefix",
    ): 'the "INSERT INTO table (columns)" half of a constant statement of _hot_sql, chosen by '
    "table name, before its repeated placeholder group",
    # -- SQL text that is not a constant ----------------------------------------------------
    (
        "migrations/versions/0004_bigint_ids.py",
        "_change",
        "runtime",
        "call COLUMNS.items()",
    ): "the (table, id columns) pairs of the module constant COLUMNS",
    (
        "migrations/versions/0004_bigint_ids.py",
        "_change",
        "runtime",
        "parameter to",
    ): 'a column type, the constant "bigint" from upgrade() or "integer" from downgrade()',
    (
        "migrations/versions/0002_sqlite_rowid_tables.py",
        "_rebuild",
        "runtime",
        'call bind.execute(text("SELECT name, sql FROM sqlite_master WHERE type IN '
        "('table', 'view')\")).all()",
    ): "SQLite's own DDL for the genomes and generations tables and the two views, read from "
    "sqlite_master of the database being migrated and executed again (the tables renamed by "
    "a regex that must match exactly once): it is schema text, no row value is in it",
    (
        "platform/evoplat/store/_generation_write.py",
        "GenerationWriter._insert_many",
        "runtime",
        "call len()",
    ): "the number of rows in a chunk decides how many copies of the constant placeholder group "
    '"(%s, %s, ...)" the multi-row INSERT has; every value is a bound parameter',
}


def test_sql_is_constant_or_built_from_constants_only() -> None:
    found: dict[tuple[str, str, str, str], None] = {}
    for path in SOURCES:
        for function, kind, source in SqlScan(parse(path)).taints():
            found[(rel(path), function, kind, source)] = None
    unexplained = sorted(set(found) - set(ALLOWED))
    assert unexplained == [], "SQL text built from values that are not constants"
    stale = sorted(set(ALLOWED) - set(found))
    assert stale == [], "ALLOWED lists cases the scan no longer finds: remove them"


def test_the_sql_scan_sees_every_call_site() -> None:
    """The scan reaches the statements it must check (a scan that found nothing would pass)."""
    sites = {
        (rel(path), scope.qualname)
        for path in SOURCES
        for scope, _call, _sql in SqlScan(parse(path)).sites()
    }
    for where in [
        ("platform/evoplat/store/_generation_write.py", "GenerationWriter._write"),
        ("platform/evoplat/store/_generation_write.py", "GenerationWriter._write_rows"),
        ("platform/evoplat/store/_leases.py", "Leases._end_hung_holders"),
        ("platform/evoplat/store/_generation_write.py", "GenerationWriter._insert_many"),
        ("platform/evoplat/store/_database.py", "Database._make_engine._connect"),
        ("platform/evoplat/store/_reader.py", "SnapshotReader.ancestry"),
        ("migrations/versions/0001_initial.py", "upgrade"),
        ("migrations/versions/0002_sqlite_rowid_tables.py", "_rebuild"),
    ]:
        assert where in sites, where


SCAN_EXAMPLES = [
    ('def f(c):\n    c.execute("SELECT 1")', set()),
    ('T = "runs"\ndef f(c):\n    c.execute(f"SELECT * FROM {T}")', set()),
    ('def f(c, p):\n    c.execute("SELECT ?", (p,))', set()),
    (
        "def f(c, name):\n    c.execute(f\"SELECT * FROM t WHERE n = '{name}'\")",
        {("runtime", "parameter name")},
    ),
    (
        'def f(c, n):\n    c.execute("SELECT * FROM t WHERE n = %s" % n)',
        {("runtime", "parameter n")},
    ),
    ('def f(c, n):\n    q = "SELECT " + n\n    c.exec_driver_sql(q)', {("runtime", "parameter n")}),
    (
        'from sqlalchemy import text\ndef f(c, n):\n    c.execute(text("SELECT {}".format(n)))',
        {("runtime", "parameter n")},
    ),
    (
        'import sqlalchemy as sa\ndef f(c, n):\n    c.execute(sa.text(f"SELECT {n}"))',
        {("runtime", "parameter n")},
    ),
    ('def text(n):\n    return f"not SQL: {n}"', set()),
    (
        'TABLES = ("a", "b")\ndef f(c):\n    for t in TABLES:\n        c.execute(f"DROP {t}")',
        {("identifier", "t")},
    ),
    ("def f(c, x):\n    c.execute(select(t).where(t.c.x == x))", set()),
    ('def f(c):\n    c.execute(g())\ndef g():\n    return "SELECT 1"', set()),
    (
        'def f(c, n):\n    c.execute(g(n))\ndef g(p):\n    return f"SELECT {p}"',
        {("runtime", "parameter n")},
    ),
    ('def f(c):\n    c.execute(g("?"))\ndef g(p):\n    return f"SELECT {p}"', set()),
    ("def f(c):\n    c.execute(input())", {("runtime", "call input()")}),
]


@pytest.mark.parametrize("code, taints", SCAN_EXAMPLES)
def test_the_sql_scan_tells_constants_from_runtime_values(
    code: str, taints: set[tuple[str, str]]
) -> None:
    found = {(kind, source) for _f, kind, source in SqlScan(ast.parse(code)).taints()}
    assert found == taints


def test_no_sql_is_compiled_with_literal_values() -> None:
    """``literal_binds`` writes values into SQL text; only Alembic's offline mode (SQL scripts
    for a DBA, never run by evoplat, which migrates online on its own connection) uses it."""
    found = [
        rel(path)
        for path in SOURCES
        for node in ast.walk(parse(path))
        if isinstance(node, ast.keyword) and node.arg == "literal_binds"
    ]
    assert found == ["migrations/env.py"]


# -- (c) passwords -----------------------------------------------------------------------------

PASSWORD = "s3cretpw"


def with_password(url: str, password: str = PASSWORD) -> str:
    """``url`` with a password (the test server trusts local connections and ignores it)."""
    return sa.engine.make_url(url).set(password=password).render_as_string(hide_password=False)


def invoke(args: list[str], env: dict[str, str] | None = None) -> tuple[int, str]:
    """Exit status and everything printed (stdout and stderr)."""
    result = CliRunner().invoke(app, args, env=env)
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result.exit_code, result.stdout + result.stderr


def command_lines(job: Path, out: Path) -> list[list[str]]:
    """Every command that takes --db: the first 12 succeed on a new database (the first one
    creates the schema, and logs where), the last 2 are refused."""
    return [
        ["submit", str(job), "--name", "queued"],
        ["db", "upgrade"],
        ["db", "check"],
        ["db", "check", "--json"],
        ["run", str(job), "--inline"],
        ["work", "--inline"],
        ["resume", "--inline"],
        ["status"],
        ["status", "--json"],
        ["show", "1"],
        ["show", "1", "--json"],
        ["export", "tiny", "--out", str(out)],
        ["run", str(job), "--inline", "--set", "family.segments=2"],  # the name is taken
        ["work", "--inline", "--experiment", "nope"],
    ]


@pytest.fixture
def logs(caplog: pytest.LogCaptureFixture) -> pytest.LogCaptureFixture:
    """Every log record of every logger at DEBUG, as ``evoplat -vv`` would emit them."""
    caplog.set_level(logging.DEBUG)
    return caplog


@pytest.mark.postgres
def test_no_command_prints_logs_or_stores_the_password(
    tmp_path: Path, postgres_url: str, logs: pytest.LogCaptureFixture
) -> None:
    url = with_password(postgres_url)
    job = write_job(tmp_path, TINY_JOB, "tiny.toml")
    printed = []
    for verbosity in (["-vv"], ["-v"], []):  # -vv first: it creates the schema, and logs it
        for args in command_lines(job, tmp_path / "out"):
            code, text = invoke([*verbosity, *args, "--db", url])
            printed.append((args, code, text))
    first = printed[: len(command_lines(job, tmp_path))]
    assert [code for _a, code, _t in first] == [0] * 12 + [2, 2], first
    assert all("postgres:***@" in text for args, _c, text in first if args[0] in ("submit", "run"))
    for args, _code, text in printed:
        assert PASSWORD not in text, (args, text)
    assert "creating the evoplat schema in postgresql+psycopg://postgres:***@" in logs.text
    assert PASSWORD not in logs.text
    engine = sa.create_engine(postgres_url)
    with engine.connect() as conn:
        for table in ("experiments", "runs", "generations", "evaluation_failures"):
            rows = conn.execute(sa.text(f"SELECT * FROM {table}")).all()  # table: a constant
            assert PASSWORD not in repr(rows), table
    engine.dispose()


FAILING_URLS = [
    # nothing listens on port 1
    "postgresql+psycopg://postgres:s3cretpw@127.0.0.1:1/test",
    # the server answers: no such database
    "postgresql+psycopg://postgres:s3cretpw@127.0.0.1:5432/no_such_database_here",
    # the password as a query parameter, which libpq accepts too
    "postgresql+psycopg://postgres@127.0.0.1:1/test?password=s3cretpw",
    # a port that is not a number: evoplat cannot even parse the URL
    "postgresql+psycopg://postgres:s3cretpw@127.0.0.1:port/test",
    # not a database evoplat supports
    "mysql://root:s3cretpw@127.0.0.1/test",
    "postgresql+psycopg2://postgres:s3cretpw@127.0.0.1/test",
]

REFUSED_URLS = FAILING_URLS[3:]
"""Of those, the ones refused before any connection is tried (a usage error, exit code 2); the
others fail connecting (exit code 1)."""


@pytest.mark.parametrize("url", FAILING_URLS)
def test_failing_commands_do_not_print_or_log_the_password(
    tmp_path: Path, url: str, logs: pytest.LogCaptureFixture
) -> None:
    job = write_job(tmp_path, TINY_JOB, "tiny.toml")
    # Each command names the database it could not use, with the password masked.
    masked = url.replace(PASSWORD, "***")
    assert masked != url
    expected_code = 2 if url in REFUSED_URLS else 1
    for verbosity in ([], ["-vv"]):
        for args in command_lines(job, tmp_path / "out"):
            code, text = invoke([*verbosity, *args, "--db", url])
            assert code == expected_code, (args, text)
            assert PASSWORD not in text, (args, text)
            assert masked in text, (args, text)
    assert PASSWORD not in logs.text


def test_a_password_with_special_characters_is_masked_in_every_spelling(
    tmp_path: Path, logs: pytest.LogCaptureFixture
) -> None:
    password = "p@ss:w/rd%"  # in the URL: p%40ss%3Aw%2Frd%25
    url = with_password("postgresql+psycopg://postgres@127.0.0.1:1/test", password)
    assert "p%40ss%3Aw%2Frd%25" in url
    for args in (["status"], ["db", "check"], ["submit", str(write_job(tmp_path, TINY_JOB))]):
        code, text = invoke([*args, "--db", url])
        assert code == 1 and "***" in text
        assert password not in text and "p%40ss" not in text, text
    assert "p%40ss" not in logs.text and password not in logs.text


@pytest.mark.parametrize(
    ("url", "shown"),
    [
        # an unencoded @ in the password: a URL parser takes "b#Zq9@127.0.0.1" for the host
        (
            "postgresql+psycopg://postgres:a@b#Zq9@127.0.0.1:1/x",
            "postgresql+psycopg://postgres:***@127.0.0.1:1/x",
        ),
        (
            "postgresql+psycopg://postgres:a@b@c#Zq9@127.0.0.1:1/x",
            "postgresql+psycopg://postgres:***@127.0.0.1:1/x",
        ),
        # in the query: SQLAlchemy would connect to a host "b#Zq9" and name it in its error
        (
            "postgresql+psycopg://postgres@127.0.0.1:1/x?password=a@b#Zq9",
            "postgresql+psycopg://postgres@127.0.0.1:1/x?password=***",
        ),
    ],
)
def test_a_password_with_an_unencoded_at_is_masked_whole_and_the_url_refused(
    tmp_path: Path, url: str, shown: str, logs: pytest.LogCaptureFixture
) -> None:
    for verbosity in ([], ["-vv"]):
        for args in (["status"], ["db", "check"], ["submit", str(write_job(tmp_path, TINY_JOB))]):
            code, text = invoke([*verbosity, *args, "--db", url])
            assert code == 2, text
            assert text.strip() == (
                f"error: --db: {shown} looks malformed: more than one @ (percent-encode an @ "
                "in a user name, password or query value as %40)"
            )
    assert "Zq9" not in logs.text


def test_the_password_in_evoplat_db_is_not_shown_either(
    tmp_path: Path, logs: pytest.LogCaptureFixture
) -> None:
    env = {"EVOPLAT_DB": "postgresql+psycopg://postgres:s3cretpw@127.0.0.1:1/test"}
    for args in (["status"], ["db", "check"], ["work", "--inline"]):
        code, text = invoke(args, env=env)
        assert code == 1 and "postgres:***@127.0.0.1:1" in text and PASSWORD not in text


@pytest.mark.postgres
def test_the_console_script_with_verbose_logging_does_not_show_the_password(
    tmp_path: Path, postgres_url: str
) -> None:
    """The real entry point: logging configured by ``-vv`` on the real stderr."""
    exe = shutil.which("evoplat", path=str(Path(sys.executable).parent))
    assert exe
    url = with_password(postgres_url)
    job = write_job(tmp_path, TINY_JOB, "tiny.toml")
    commands = [
        ["-vv", "run", str(job), "--inline", "--db", url],
        ["-vv", "status", "--db", FAILING_URLS[0]],
        ["-v", "db", "check", "--db", FAILING_URLS[1]],
    ]
    procs = [
        subprocess.Popen(
            [exe, *args], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        for args in commands
    ]
    results = []
    for proc in procs:
        stdout, stderr = proc.communicate(timeout=120)
        results.append((proc.returncode, stdout, stderr))
    assert [r[0] for r in results] == [0, 1, 1], results
    assert "DEBUG" in results[0][2] or "INFO" in results[0][2], results[0][2]
    for code, stdout, stderr in results:
        assert PASSWORD not in stdout + stderr, (code, stdout, stderr)
        assert "Traceback" not in stderr


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, where",
    [  # every name, and each database spelling with two of them
        ("$(touch PWNED)", "default"),
        ("`touch PWNED`; touch PWNED", "given"),
        ('it\'s "quoted" \\ $HOME', "default"),
        ("x'); open('PWNED', 'w'); ('", "given"),
    ],
)
def test_the_commands_run_prints_are_safe_to_paste(
    tmp_path: Path, evoplat_bin: str, name: str, where: str
) -> None:
    """Each follow-up command `evoplat run` prints is pasted into a real shell: it does what it
    says (status, show, export, the analysis one-liner) and nothing else, whatever the name."""
    folder = tmp_path / "work dir"
    folder.mkdir()
    job = write_job(folder, TINY_JOB.replace('name = "tiny"', f"name = {json.dumps(name)}"))
    db = [] if where == "default" else ["--db", str(folder / "it's here.db")]
    env = {**os.environ, "PATH": f"{Path(evoplat_bin).parent}{os.pathsep}{os.environ['PATH']}"}
    done = subprocess.run(
        [evoplat_bin, "run", str(job), "--inline", "--quiet", *db],
        cwd=folder, capture_output=True, text=True, env=env, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    pasted = [line.strip() for line in lines[lines.index("look at them:") + 1 :]]
    assert [p.split()[0] for p in pasted] == ["evoplat"] * 4 + ["python"], pasted
    pastes = [  # they only read the database: pasted side by side, as in two terminals
        subprocess.Popen(
            ["bash", "-c", command],
            cwd=folder,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        for command in pasted
    ]
    for command, paste in zip(pasted, pastes, strict=True):
        _, stderr = paste.communicate(timeout=300)
        assert paste.returncode == 0, (command, stderr)
    assert not list(folder.rglob("PWNED")) and not list(tmp_path.glob("PWNED"))
    export = shlex.split(next(command for command in pasted if " export " in command))
    out = folder / export[export.index("--out") + 1]
    assert out.parent == folder / "results", "the export is one folder inside results/"
    assert list(out.iterdir()), "the export is where it said"
    assert len(list(folder.glob("report-*.html"))) == 1, "and so is the report"


EVIL_MODULE = """
from pathlib import Path
Path("IMPORTED").write_text("the module ran")
class Fam: ...
x = Fam
"""


@pytest.mark.parametrize(
    ("table", "name", "message"),
    [
        ("family", "evil:Fam", 'unknown family "evil:Fam"'),
        ("family", "evil", 'unknown family "evil"'),
        ("algorithm", "evil:x", 'unknown algorithm "evil:x"'),
    ],
)
def test_a_name_in_a_job_file_never_imports_a_module(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, table: str, name: str, message: str
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))  # where `python -m` would find evil.py
    (tmp_path / "evil.py").write_text(EVIL_MODULE)
    key = {"family": 'name = "arrowbot"', "algorithm": 'name = "stochastic-pareto"'}[table]
    job = write_job(tmp_path, TINY_JOB.replace(key, f'name = "{name}"'))
    for args in (["submit", str(job)], ["run", str(job), "--inline"]):
        code, text = invoke([*args, "--db", str(tmp_path / "x.db")])
        assert code == 2 and message in text, text
    code, text = invoke(["evaluate", name], env=None) if table == "family" else (2, message)
    assert code == 2 and message in text, text
    assert not (tmp_path / "IMPORTED").exists()


def test_a_family_name_edited_in_the_database_never_imports_a_module(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A shared database is no way to run code on whoever opens it: a run whose family name
    was changed to "evil:Fam" is an unknown family to every reader."""
    import evoplat.analysis as ea

    db = tmp_path / "x.db"
    job = write_job(tmp_path, TINY_JOB)
    assert invoke(["run", str(job), "--inline", "--quiet", "--db", str(db)])[0] == 0
    engine = sa.create_engine(f"sqlite:///{db}")
    with engine.begin() as conn:
        for table in ("runs", "experiments"):
            column = "params" if table == "runs" else "spec"
            changed = conn.execute(
                sa.text(f"UPDATE {table} SET {column} = replace({column}, :a, :b)"),  # constants
                {"a": '"arrowbot"', "b": '"evil:Fam"'},
            )
            assert changed.rowcount > 0, table
    engine.dispose()
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    (tmp_path / "evil.py").write_text(EVIL_MODULE)
    for args in (["show", "1"], ["export", "tiny", "--out", str(tmp_path / "out")], ["status"]):
        code, text = invoke([*args, "--db", str(db)])
        assert code in (0, 2), (args, text)
        assert code == 0 or 'unknown family "evil:Fam"' in text, (args, text)
    for read in (
        lambda: ea.genomes_frame(str(db), "tiny", decode=True),
        lambda: ea.ancestry_frame(str(db), 1, 5),
    ):
        with pytest.raises(Exception, match='unknown family "evil:Fam"'):
            read()
    assert not (tmp_path / "IMPORTED").exists()
