"""Replaying runs of the original evolution server (``evoplat reproduce``).

Reads the server's configuration (``evs.ini``) and its best-individual log, runs the same
experiment in ``rng = "evs-legacy"`` mode and compares, generation by generation, the best
individual's score (as the server printed it), id and genome, and every member of the logged Pareto
fronts (2018 Arrowbot server) or sorted populations (2015 GRN server).
"""

from __future__ import annotations

from evoplat.reproduce._compare import Difference, compare_run
from evoplat.reproduce._files import (
    FRONT_ARCHIVE,
    BestLog,
    LoggedGenome,
    MemberLogs,
    afpr,
    logs_for_replay,
    read_best_log,
    read_front_logs,
    read_ini,
    read_population_logs,
)
from evoplat.reproduce._translate import Dialect, dialect_of, job_document, logged_values

__all__ = [
    "FRONT_ARCHIVE",
    "BestLog",
    "Dialect",
    "Difference",
    "LoggedGenome",
    "MemberLogs",
    "afpr",
    "compare_run",
    "dialect_of",
    "job_document",
    "logged_values",
    "logs_for_replay",
    "read_best_log",
    "read_front_logs",
    "read_ini",
    "read_population_logs",
]
