"""Naming this process the way lease owners do: ``host:pid:start`` (the driver's
``runs.lease_owner`` adds ``:nonce``; the store tags its Postgres sessions with it)."""

from __future__ import annotations

import os
import socket

import psutil


def this_process() -> tuple[str, int, float]:
    """This process's host name, pid and start time (seconds since the epoch)."""
    pid = os.getpid()
    return socket.gethostname(), pid, psutil.Process(pid).create_time()


def process_tag(host: str, pid: int, started: float) -> str:
    """``host:pid:start``, as a lease owner begins."""
    return f"{host}:{pid}:{started:.2f}"


def tag_of_owner(owner: str) -> str:
    """The ``host:pid:start`` part of a lease owner ``host:pid:start:nonce``."""
    return owner.rsplit(":", 1)[0]
