"""Lease owners name where their driver runs (host, boot, pid namespace): a holder is judged
dead by its pid only where that pid means the same process - the same host name, boot and pid
namespace as the judge's. Anywhere else (another container or pid namespace on a host of the
same name, a clone of the machine) and for owners that do not say where they ran (written by an
older evoplat), only the lease's expiry counts."""

from __future__ import annotations

import shutil
import socket
import subprocess
import sys

import psutil
import pytest

from evoplat._process import parse_owner, tag_of_owner, this_place
from evoplat.driver import Owner, holder_is_dead

NAMESPACED = ("unshare", "--pid", "--fork", "--kill-child", "--mount-proc")


def gone_process() -> tuple[int, float]:
    """The pid and start time of a process that has exited (and been reaped)."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    started = psutil.Process(proc.pid).create_time()
    proc.wait()
    return proc.pid, started


def test_a_gone_holder_is_dead_only_where_its_pid_means_the_same_process() -> None:
    here = this_place()
    assert here is not None, "this test needs Linux with this process's /proc"
    namespace, boot = here.split("@")
    pid, started = gone_process()
    host = socket.gethostname()
    assert holder_is_dead(str(Owner(host, pid, started, "gone", here)))
    assert not holder_is_dead(str(Owner.this_process()))
    # The same host name, pid and start time, elsewhere: another pid namespace, another boot
    # (a cloned machine), another host, a place that could not be read.
    for place in (f"{int(namespace) + 1}@{boot}", f"{namespace}@{'0' * 8}-{boot[9:]}", None):
        assert not holder_is_dead(str(Owner(host, pid, started, "gone", place))), place
    assert not holder_is_dead(str(Owner("elsewhere", pid, started, "gone", here)))
    # An owner from before the place was recorded could be in another namespace: only its
    # lease's expiry tells.
    assert not holder_is_dead(f"{host}:{pid}:{started:.2f}:0a1b2c3d")
    assert not holder_is_dead("not an owner")


def test_owner_text_round_trips_and_older_owners_still_parse() -> None:
    owner = Owner.this_process()
    text = str(owner)
    assert Owner.parse(text) == Owner(owner.host, owner.pid, round(owner.started, 2), owner.nonce)
    assert text.split(":")[:2] == [owner.host, str(owner.pid)]  # host:pid first, as before
    assert tag_of_owner(text) == f"{owner.host}:{owner.pid}:{owner.started:.2f}"
    old = parse_owner("a:b:12:1700000000.25:cafe")  # a host name with a colon, older form
    assert old is not None
    assert (old.host, old.pid, old.place, old.nonce) == ("a:b", 12, None, "cafe")
    assert tag_of_owner("a:b:12:1700000000.25:cafe") == "a:b:12:1700000000.25"
    unknown = Owner.parse("h:7:1.00:unknown:n")
    assert unknown is not None and unknown.place is None and str(unknown) == "h:7:1.00:unknown:n"
    assert len(str(Owner("h" * 64, 4194304, 2e9, "ffffffff"))) <= 200  # runs.lease_owner


def test_drivers_in_two_pid_namespaces_judge_each_other_alive() -> None:
    """A live process in another pid namespace of this host (as a container sharing the host's
    name) is not judged dead from here, and it does not judge this process dead: each one's pid
    names another process, or none, in the other's namespace."""
    if shutil.which("unshare") is None or subprocess.run([*NAMESPACED, "true"]).returncode:
        pytest.skip("needs unshare and the right to make a pid namespace (root)")
    here = str(Owner.this_process())
    script = (
        "import sys\n"
        "from evoplat.driver import Owner, holder_is_dead\n"
        "print(Owner.this_process(), holder_is_dead(sys.argv[1]), flush=True)\n"
        "sys.stdin.read()\n"  # alive until the test has judged it
    )
    child = subprocess.Popen(
        [*NAMESPACED, sys.executable, "-c", script, here],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout is not None
        there, judged_here_dead = child.stdout.readline().split()
        assert judged_here_dead == "False"
        owner = Owner.parse(there)
        assert owner is not None and owner.host == socket.gethostname()
        assert owner.place is not None and owner.place != this_place()
        assert not holder_is_dead(there)
    finally:
        child.communicate("", timeout=60)
    assert child.returncode == 0
