"""Lease owners: who holds a run, and whether that holder is known to be gone."""

from __future__ import annotations

import secrets
import socket
from dataclasses import dataclass

import psutil

from evoplat._process import process_tag, this_process


@dataclass(frozen=True)
class Owner:
    """A driver process as named in the ``runs.lease_owner`` column: ``host:pid:start:nonce``."""

    host: str
    pid: int
    started: float
    nonce: str

    @classmethod
    def this_process(cls) -> Owner:
        return cls(*this_process(), secrets.token_hex(4))

    def __str__(self) -> str:
        return f"{process_tag(self.host, self.pid, self.started)}:{self.nonce}"

    @classmethod
    def parse(cls, text: str) -> Owner | None:
        parts = text.rsplit(":", 3)
        if len(parts) != 4:
            return None
        host, pid, started, nonce = parts
        try:
            return cls(host, int(pid), float(started), nonce)
        except ValueError:
            return None


def holder_is_dead(owner_text: str) -> bool:
    """True when the lease holder ran on this host and its process no longer exists.

    A holder on another host, or one that cannot be identified, is not known to be dead (its
    lease has to expire instead). A reused pid is told apart by the process start time.
    """
    owner = Owner.parse(owner_text)
    if owner is None or owner.host != socket.gethostname():
        return False
    try:
        proc = psutil.Process(owner.pid)
        if proc.status() == psutil.STATUS_ZOMBIE:
            return True
        return bool(abs(proc.create_time() - owner.started) > 1.0)
    except psutil.NoSuchProcess:
        return True
    except psutil.Error:
        return False
