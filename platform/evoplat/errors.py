"""Every error evoplat raises on purpose derives from :class:`EvoplatError`.

The hierarchy::

    EvoplatError
    ├── InputError                 bad input a user can fix (CLI exit status 2)
    │   ├── JobFileError           a job file or --set override: file, key, what was expected
    │   ├── ParamError             a family or algorithm parameter (raised by the contracts)
    │   ├── GenomeFormatError      a genome's JSON form or stored bytes cannot be decoded
    │   ├── NotFoundError          no such experiment, run, genome or family
    │   └── ExperimentExistsError  an experiment of that name is in the database already
    ├── StoreError                 the database (CLI exit status 1)
    │   ├── DatabaseUnavailableError   cannot connect / open
    │   ├── SchemaMismatchError    the database is at another schema revision
    │   ├── CorruptRecordError     a stored record (e.g. a genome's bytes) cannot be decoded
    │   └── LeaseLostError         another driver holds the run now
    └── ExecutionError             running the work (CLI exit status 1)
        ├── ClusterUnavailableError    Ray cannot be started or reached
        └── EvaluationError        a family could not make or evaluate a genome

The CLI prints ``error: <message>`` on one line for each of these, so every message is written
to be read alone: what was wrong, what was expected, what to do.
"""

from __future__ import annotations

import json

__all__ = [
    "ClusterUnavailableError",
    "CorruptRecordError",
    "DatabaseUnavailableError",
    "EvaluationError",
    "EvoplatError",
    "ExecutionError",
    "ExperimentExistsError",
    "GenomeFormatError",
    "InputError",
    "JobFileError",
    "LeaseLostError",
    "NotFoundError",
    "ParamError",
    "SchemaMismatchError",
    "StoreError",
]


class EvoplatError(Exception):
    """Base class of every error evoplat raises on purpose."""

    exit_code = 1


class InputError(EvoplatError):
    """Input that a user can correct; nothing was changed."""

    exit_code = 2


class ParamError(InputError):
    """A parameter had the wrong type or value.

    Attributes:
        key: the parameter's name (a dotted path once the job layer has seen it).
        expected: what would have been accepted, in words.
        got: the value that was given.
    """

    def __init__(
        self,
        key: str,
        expected: str,
        got: object = None,
        *,
        has_got: bool = True,
        detail: str | None = None,
    ):
        self.key = key
        self.expected = expected
        self.got = got
        self.has_got = has_got
        if detail is None:
            detail = f"expected {expected}"
            if has_got:
                detail += f", got {_show(got)}"
        self.detail = detail
        super().__init__(f"{key}: {detail}")

    def with_prefix(self, prefix: str) -> ParamError:
        """The same error with ``prefix.`` in front of its key."""
        return ParamError(
            f"{prefix}.{self.key}",
            self.expected,
            self.got,
            has_got=self.has_got,
            detail=self.detail,
        )


def _show(value: object) -> str:
    """A value as a job file would spell it (strings quoted, booleans lower case)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        # JSON's escapes are TOML's: quotes, backslashes and control characters (a newline
        # would break the one-line message) are escaped.
        return json.dumps(value, ensure_ascii=False)
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


class JobFileError(InputError):
    """A job file (or an override) is malformed; names the file and, where known, the key."""

    def __init__(self, source: str, message: str, key: str | None = None):
        self.source = source
        self.key = key
        self.detail = message
        shown = key if key is None or key.isprintable() else json.dumps(key, ensure_ascii=False)
        where = f"{source}: {shown}: " if key else f"{source}: "
        super().__init__(where + message)


class GenomeFormatError(InputError):
    """A genome's JSON form or stored bytes are not a valid genome of its family."""


class NotFoundError(InputError):
    """No experiment, run, genome or family of that name or id."""


class ExperimentExistsError(InputError):
    """An experiment of that name is in the database already (perhaps created a moment ago by
    another submission of the same job: :func:`evoplat.driver.submit` checks)."""


class StoreError(EvoplatError):
    """The database failed or refused."""


class DatabaseUnavailableError(StoreError):
    """The database cannot be opened or reached."""


class SchemaMismatchError(StoreError):
    """The database's schema revision is not the one this evoplat uses."""


class CorruptRecordError(StoreError):
    """A record in the database cannot be decoded (e.g. a genome's stored bytes): the database
    was changed outside evoplat. Names the database, the run and the record."""


class LeaseLostError(StoreError):
    """The run's lease is held by another driver (or expired and was taken over)."""


class ExecutionError(EvoplatError):
    """Distributing or running evaluations failed."""


class ClusterUnavailableError(ExecutionError):
    """Ray could not be started, or the given cluster address does not answer."""


class EvaluationError(ExecutionError):
    """A family could not make or evaluate a genome: it broke its contract (a metric missing,
    the wrong number of values) or met a genome it cannot vary. Raised in a work unit, it is
    retried like any failure and then fails the run with its message."""
