"""Lease owners: who holds a run, and whether that holder is known to be gone."""

from __future__ import annotations

import secrets
import socket
from dataclasses import dataclass, field

import psutil

from evoplat._process import owner_text, parse_owner, this_place, this_process


@dataclass(frozen=True)
class Owner:
    """A driver process as named in the ``runs.lease_owner`` column:
    ``host:pid:start:place:nonce`` (see :mod:`evoplat._process`). ``place`` (its pid namespace
    and the machine's boot) is this process's unless given; ``None``: not known."""

    host: str
    pid: int
    started: float
    nonce: str
    place: str | None = field(default_factory=this_place)

    @classmethod
    def this_process(cls) -> Owner:
        """This process, with a new nonce."""
        return cls(*this_process(), secrets.token_hex(4))

    def __str__(self) -> str:
        return owner_text(self.host, self.pid, self.started, self.place, self.nonce)

    @classmethod
    def parse(cls, text: str) -> Owner | None:
        """The owner named by ``text`` (``None``: not an owner's text). An owner written by
        an evoplat that did not record the place (``host:pid:start:nonce``) has ``place``
        ``None``."""
        parts = parse_owner(text)
        if parts is None:
            return None
        return cls(parts.host, parts.pid, parts.started, parts.nonce, parts.place)


def holder_is_dead(owner_text: str) -> bool:
    """True when the lease holder ran where this process runs and no longer exists.

    "Where this process runs" is the same host name, the same boot of the machine and the same
    pid namespace: only there does a pid name the same process. A holder anywhere else - in
    another container or pid namespace on a host of the same name, on a clone of this machine,
    or one whose place is not known (an owner written before evoplat recorded it, or by a
    process that could not read it) - is not known to be dead: its lease has to expire
    instead. A reused pid is told apart by the process start time.
    """
    owner = Owner.parse(owner_text)
    here = this_place()
    if (
        owner is None
        or owner.place is None
        or here is None
        or owner.place != here
        or owner.host != socket.gethostname()
    ):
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
