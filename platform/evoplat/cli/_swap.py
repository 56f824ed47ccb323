"""Replacing a folder whole: write the new one beside it, then switch with one rename.

``evoplat export`` writes its files into a new hidden folder beside ``--out`` and renames that
folder into place, so the folder at ``--out`` is always either the whole earlier export or the
whole new one. On Linux the switch is one ``renameat2(RENAME_EXCHANGE)``, which swaps the two
folders atomically; where the system or the file system cannot swap (another OS, NFS), the
earlier folder is first renamed aside and the new one then renamed into place, so a process
killed between those two renames leaves no folder at ``--out`` - never a mix of two.

The hidden folders are named ``.evoplat-export-HOST-PID-START-TOKEN`` after the process that
writes them (``START``: its start time in hundredths of a second). One whose process is gone -
killed while writing, or between the switch and removing the earlier folder - is removed by
the next export into the same parent folder. A process is gone when it ran on this host and
no process with its pid and start time exists; folders of other hosts are left alone (their
process may be alive), as is anything that an export did not write.
"""

from __future__ import annotations

import ctypes
import errno
import os
import re
import secrets
import socket
import stat
import sys
from collections.abc import Callable
from pathlib import Path

import psutil

PREFIX = ".evoplat-export-"
_NAME = re.compile(rf"^{re.escape(PREFIX)}(?P<host>.+)-(?P<pid>\d+)-(?P<start>\d+)-[0-9a-f]+$")
_AT_FDCWD = -100
_RENAME_EXCHANGE = 2
_CANNOT_EXCHANGE = {errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP, errno.ENOTSUP}

Owns = Callable[[str], bool]
"""Whether a file name is one that the writer of these folders writes."""


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9.-]", "_", socket.gethostname()) or "host"


def make_beside(target: Path) -> Path:
    """A new empty hidden folder in ``target``'s parent, named after this process, with the
    permissions ``target`` has (or a new folder would get)."""
    pid = os.getpid()
    start = round(psutil.Process(pid).create_time() * 100)
    while True:
        folder = target.parent / f"{PREFIX}{_host()}-{pid}-{start}-{secrets.token_hex(4)}"
        try:
            folder.mkdir(mode=0o777)  # less the umask, as a folder made by mkdir
            break
        except FileExistsError:
            continue
    try:
        mode = stat.S_IMODE(target.stat().st_mode)
    except OSError:
        return folder
    folder.chmod(mode)
    return folder


def writer_is_gone(name: str) -> bool:
    """Whether ``name`` is a hidden folder of a process of this host that no longer runs."""
    match = _NAME.match(name)
    if match is None or match["host"] != _host():
        return False
    pid, start = int(match["pid"]), int(match["start"]) / 100
    if pid == os.getpid():
        return False
    try:
        proc = psutil.Process(pid)
        if proc.status() == psutil.STATUS_ZOMBIE:
            return True
        return bool(abs(proc.create_time() - start) > 1.0)  # the pid was reused
    except (psutil.NoSuchProcess, OverflowError, ValueError):
        return True
    except psutil.Error:
        return False


def remove_stale(parent: Path, owns: Owns) -> None:
    """Remove the hidden folders in ``parent`` whose writer is gone (see the module docstring)."""
    try:
        entries = list(parent.iterdir())
    except OSError:
        return
    for entry in entries:
        if writer_is_gone(entry.name) and entry.is_dir() and not entry.is_symlink():
            remove_folder(entry, owns)


def remove_folder(folder: Path, owns: Owns) -> bool:
    """Remove ``folder`` with the files it holds that ``owns`` names and the hidden folders
    inside it; whatever else it holds is kept, and so is the folder. Errors are ignored (a
    later export tries again); returns whether the folder is gone."""
    try:
        if not os.access(folder, os.W_OK | os.X_OK) and folder.stat().st_uid == os.geteuid():
            folder.chmod(0o700)  # a folder made read-only by its owner can still be emptied
        entries = list(folder.iterdir())
    except OSError:
        return False
    for entry in entries:
        try:
            if entry.is_dir() and not entry.is_symlink():
                if entry.name.startswith(PREFIX):
                    remove_folder(entry, owns)
            elif owns(entry.name):
                entry.unlink()
        except OSError:
            pass
    try:
        folder.rmdir()
    except OSError:
        return False
    return True


def foreign_entries(target: Path, owns: Owns) -> list[str]:
    """The names in folder ``target`` that its writer did not write (none if it is missing)."""
    try:
        entries = list(target.iterdir())
    except FileNotFoundError:
        return []
    return sorted(
        entry.name
        for entry in entries
        if not (
            entry.name.startswith(PREFIX)
            if entry.is_dir() and not entry.is_symlink()
            else owns(entry.name) and not entry.is_symlink()
        )
    )


def sync_folder(folder: Path) -> None:
    """Flush ``folder``'s files and the folder itself to the disk, so that what a rename puts
    in place survives a power loss too."""
    for entry in folder.iterdir():
        if entry.is_file():
            fd = os.open(entry, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
    _sync_dir(folder)


def _sync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError as exc:
        if exc.errno not in (errno.EINVAL, errno.EBADF, errno.EROFS):
            raise
    finally:
        os.close(fd)


def exchange(a: Path, b: Path) -> bool:
    """Swap folders ``a`` and ``b`` in one atomic rename (Linux's ``renameat2`` with
    ``RENAME_EXCHANGE``); ``False`` if this system or file system cannot, with nothing done."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):  # a libc without it (glibc before 2.28, musl)
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p]
    renameat2.argtypes += [ctypes.c_uint]
    renameat2.restype = ctypes.c_int
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    code = ctypes.get_errno()
    if code in _CANNOT_EXCHANGE:
        return False
    raise OSError(code, os.strerror(code), str(b))


def switch(
    new: Path, target: Path, *, swap: Callable[[Path, Path], bool] = exchange
) -> Path | None:
    """Put folder ``new`` (beside ``target``) at ``target``.

    A missing or empty ``target`` is replaced by one ``rename``; a full one is swapped with
    ``new`` by ``swap`` (:func:`exchange`), or, where that cannot be done, renamed aside first.
    Returns where the earlier folder is now (to be removed), or ``None`` if there was none.
    """
    try:
        os.rename(new, target)
        return None
    except OSError as exc:
        if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST):
            raise
    if swap(new, target):
        return new
    aside = make_beside(target)
    os.rename(target, aside)  # over the empty folder just made
    try:
        os.rename(new, target)
    except OSError:
        os.rename(aside, target)
        raise
    return aside


def sync_parent(target: Path) -> None:
    """Flush the rename of ``target`` to the disk."""
    _sync_dir(target.parent)
