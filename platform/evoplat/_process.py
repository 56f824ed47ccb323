"""Naming this process the way lease owners do.

A lease owner (``runs.lease_owner``) is ``host:pid:start:place:nonce``: the host name, the pid
and start time (seconds since the epoch, two decimals), where the process runs - its pid
namespace and the machine's boot, ``PIDNS@BOOT_ID`` (``unknown`` where that cannot be read) -
and a random nonce. The store tags its Postgres sessions with ``host:pid:start``. Owners of
evoplat before the place was recorded are ``host:pid:start:nonce``; they still parse.
"""

from __future__ import annotations

import functools
import os
import re
import socket
import sys
import time
from dataclasses import dataclass

import psutil

UNKNOWN_PLACE = "unknown"
"""The place of a process whose pid namespace or boot cannot be read."""

_PLACE = r"\d+@[0-9A-Za-z-]+"
_OWNER = re.compile(
    rf"(?P<host>.*):(?P<pid>\d+):(?P<started>\d+(?:\.\d+)?):"
    rf"(?P<place>{_PLACE}|{UNKNOWN_PLACE}):(?P<nonce>[^:]*)",
    re.DOTALL,
)


@functools.cache
def this_place() -> str | None:
    """Where this process runs: ``PIDNS@BOOT_ID`` (the inode of its pid namespace and the
    kernel's boot id), or ``None`` where its pids cannot be judged from here.

    Host name, pid and start time tell a process apart only within one pid namespace of one
    boot of one machine: containers sharing the host's name (``--network host``, Kubernetes
    ``hostNetwork``) and cloned machines have the same host name but other processes. ``None``
    off Linux, without a readable ``/proc``, and when ``/proc`` shows another pid namespace
    than this process's (``unshare --pid`` without ``--mount-proc``): looking a pid up there
    would find someone else's process.
    """
    if not sys.platform.startswith("linux"):
        return None
    try:
        if int(os.readlink("/proc/self")) != os.getpid():
            return None
        namespace = os.stat("/proc/self/ns/pid").st_ino
        with open("/proc/sys/kernel/random/boot_id", encoding="ascii") as f:
            boot = f.read().strip()
    except (OSError, ValueError):
        return None
    if not re.fullmatch(r"[0-9A-Za-z-]+", boot):
        return None
    return f"{namespace}@{boot}"


@functools.cache
def _started(pid: int) -> float:
    if sys.platform.startswith("linux") and this_place() is None:
        # /proc is not this process's (or unreadable): psutil would read another's start.
        return time.time()
    return float(psutil.Process(pid).create_time())


def this_process() -> tuple[str, int, float]:
    """This process's host name, pid and start time (seconds since the epoch)."""
    pid = os.getpid()
    return socket.gethostname(), pid, _started(pid)


def process_tag(host: str, pid: int, started: float) -> str:
    """``host:pid:start``, as a lease owner begins."""
    return f"{host}:{pid}:{started:.2f}"


@dataclass(frozen=True)
class OwnerParts:
    """The fields of a lease owner's text; ``place`` is ``None`` when it is not known
    (written as ``unknown``, or an owner of the older form without a place)."""

    host: str
    pid: int
    started: float
    place: str | None
    nonce: str


def parse_owner(text: str) -> OwnerParts | None:
    """The fields of a lease owner ``host:pid:start:place:nonce`` (or of the older
    ``host:pid:start:nonce``); ``None`` for any other text."""
    found = _OWNER.fullmatch(text)
    if found is not None:
        place = found["place"]
        return OwnerParts(
            found["host"],
            int(found["pid"]),
            float(found["started"]),
            None if place == UNKNOWN_PLACE else place,
            found["nonce"],
        )
    parts = text.rsplit(":", 3)
    if len(parts) != 4:
        return None
    host, pid, started, nonce = parts
    try:
        return OwnerParts(host, int(pid), float(started), None, nonce)
    except ValueError:
        return None


def owner_text(host: str, pid: int, started: float, place: str | None, nonce: str) -> str:
    """A lease owner's text: ``host:pid:start:place:nonce``."""
    return f"{process_tag(host, pid, started)}:{place or UNKNOWN_PLACE}:{nonce}"


def tag_of_owner(owner: str) -> str:
    """The ``host:pid:start`` part of a lease owner (the tag of its Postgres sessions)."""
    parts = parse_owner(owner)
    if parts is None:
        return owner.rsplit(":", 1)[0]
    return process_tag(parts.host, parts.pid, parts.started)
