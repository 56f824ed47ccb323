"""Hosts made of Linux namespaces, for tests of what crosses a network.

A :class:`Network` is a switch (a bridge in a network namespace of its own) and any number of
:class:`Host` s, each a network namespace joined to the switch by a veth pair, with an address
the network assigns from a private /24, and a mount namespace of its own in which ``/tmp`` is
a private tmpfs and ``/etc/hosts`` names every host of the network, its own host name, and
(by default) its own process ids. A host lives as long as a
holder process (``sleep``) that owns its namespaces; commands run on it with ``nsenter``.

Why a private ``/tmp``: Ray's processes on one machine talk over unix sockets under
``/tmp/ray``, which do not care about network namespaces, so without it a process on one host
would reach another host's raylet, and a test could pass for the wrong reason.

The hosts run the test's own checkout and Python environment, wherever they are: a checkout or
virtualenv under ``/tmp`` is bound into each host's private ``/tmp`` at its own path, and
commands run in the network's shared folder (under ``/var/tmp``, mode 755), which every user
can enter: ``runuser -u postgres`` in a checkout under a mode-700 home would fail in ``getcwd``.

Nothing here touches the root namespace's interfaces, routes or files: the network's
interfaces live only inside its own namespaces, and :meth:`Network.close` kills every process
in them and deletes them, whatever state a test left them in.
"""

from __future__ import annotations

import contextlib
import functools
import itertools
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import psutil

from waiting import BACKSTOP, ProcessGone, log_tail, wait_until

_NETWORKS = itertools.count()
CHECKOUT = Path(__file__).resolve().parents[1]
# The environment the tests run in (not necessarily CHECKOUT/.venv): the hosts run the same.
VENV_BIN = str(Path(sys.executable).absolute().parent)


@functools.cache
def available() -> str | None:
    """Why hosts cannot be made here, in one line (``None`` when they can): they need root,
    iproute2's ``ip netns``, nsenter and unshare, and the right to make namespaces (which a
    container may withhold even from root). Tried once, on a namespace made and deleted."""
    if os.geteuid() != 0:
        return "network namespaces need root (the tests run as an unprivileged user)"
    for tool in ("ip", "nsenter", "unshare"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed"
    probe = f"evp{os.getpid()}n{next(_NETWORKS)}-probe"  # removed as a leftover if we die
    steps = [
        ["ip", "netns", "add", probe],
        ["ip", "netns", "exec", probe, "unshare", "--mount", "--uts", "--propagation",
         "private", "--pid", "--fork", "--mount-proc", "true"],
    ]  # fmt: skip
    try:
        for step in steps:
            done = subprocess.run(step, capture_output=True, text=True, check=False)
            if done.returncode != 0:
                said = (done.stderr.strip().splitlines() or [f"exit {done.returncode}"])[-1]
                return f"`{' '.join(step[:3])}` fails here: {said}"
    finally:
        subprocess.run(["ip", "netns", "delete", probe], capture_output=True, check=False)
    return None


def _under_tmp() -> list[Path]:
    """The folders of the checkout and its Python environment that a private ``/tmp`` would
    hide, outermost only (both the paths as named and as resolved, for symlinked ones)."""
    named = [CHECKOUT, Path(sys.prefix), Path(sys.base_prefix), Path(VENV_BIN)]
    found = {p for path in named for p in (path.absolute(), path.resolve())}
    hidden = sorted(p for p in found if p.is_relative_to("/tmp") and p != Path("/tmp"))
    return [p for p in hidden if not any(p != q and p.is_relative_to(q) for q in hidden)]


def _as_user(user: str | None, argv: Sequence[str]) -> list[str]:
    """``argv``, run as ``user`` when one is given (Postgres refuses to run as root)."""
    return list(argv) if user is None else ["runuser", "-u", user, "--", *argv]


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


class Host:
    """One host of a :class:`Network`: ``name`` resolves to ``address`` on every host."""

    def __init__(self, network: Network, name: str, index: int, address: str):
        self.network = network
        self.name = name
        self.address = address
        self.netns = f"{network.prefix}-{name}"
        self.port = f"p{index}"  # its switch port, in the switch's namespace
        self._holder: subprocess.Popen[str] | None = None
        self._init = 0

    def _start(self, hosts_file: Path) -> None:
        self.network.ns_created.append(self.netns)
        _ip("netns", "add", self.netns)
        _ip("-n", self.network.switch, "link", "add", self.port, "type", "veth",
            "peer", "name", "eth0", "netns", self.netns)  # fmt: skip
        _ip("-n", self.network.switch, "link", "set", self.port, "master", "br0", "up")
        _ip("-n", self.netns, "addr", "add", f"{self.address}/24", "dev", "eth0")
        _ip("-n", self.netns, "link", "set", "eth0", "up")
        _ip("-n", self.netns, "link", "set", "lo", "up")
        # A default route through the switch, as a real host has one: Ray finds its own
        # address by asking the kernel which source it would use toward a public address.
        _ip("-n", self.netns, "route", "add", "default", "dev", "eth0")
        steps = [f"hostname {self.name}", f"mount --bind {shlex.quote(str(hosts_file))} /etc/hosts"]
        if self.network.private_tmp:
            steps += self._private_tmp()
        script = " && ".join([*steps, "echo ready", "exec sleep infinity"])
        self._holder = subprocess.Popen(
            ["ip", "netns", "exec", self.netns, *self.network.unshare, "sh", "-c", script],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        assert self._holder.stdout is not None
        line = self._holder.stdout.readline()
        if line.strip() != "ready":
            err = self._holder.stderr.read() if self._holder.stderr else ""
            raise RuntimeError(f"host {self.name} did not start: {err.strip()}")
        # The holder is unshare's child when the host has a PID namespace of its own.
        children = psutil.Process(self._holder.pid).children()
        self._init = children[0].pid if children else self._holder.pid

    def _private_tmp(self) -> list[str]:
        """Shell steps that mount a fresh tmpfs on ``/tmp`` with the checkout and its Python
        environment bound into it at their own paths (see the module docstring). The tmpfs is
        filled at a staging folder, then moved onto ``/tmp``: once mounted there, the folders
        to bind would be hidden."""
        stage = self.network.shared / f"tmp-{self.name}"
        stage.mkdir()
        steps = [f"mount -t tmpfs -o size=4g,mode=1777 evoplat-host {shlex.quote(str(stage))}"]
        for folder in _under_tmp():
            inside = shlex.quote(str(stage / folder.relative_to("/tmp")))
            steps += [f"mkdir -p {inside}", f"mount --bind {shlex.quote(str(folder))} {inside}"]
        return [*steps, f"mount --move {shlex.quote(str(stage))} /tmp"]

    @property
    def pid(self) -> int:
        """The holder's process id (in the test's PID namespace)."""
        return self._init

    def command(self, argv: Sequence[str]) -> list[str]:
        """``argv`` as a command that runs on this host, in the network's shared folder."""
        spaces = ["-m", "-n", "-u", "-p"] if self.network.own_pids else ["-m", "-n", "-u"]
        where = f"--wd={self.network.shared}"
        return ["nsenter", "-t", str(self.pid), *spaces, where, "--", *argv]

    def env(self, extra: dict[str, str] | None = None) -> dict[str, str]:
        """The environment of a command on this host: the test's, with .venv/bin first."""
        env = dict(os.environ)
        env["PATH"] = f"{VENV_BIN}:{env.get('PATH', '/usr/bin:/bin')}"
        env["RAY_USAGE_STATS_ENABLED"] = "0"
        # The hosts' names are in their /etc/hosts, and no DNS server answers inside the
        # namespaces; gRPC's own resolver (c-ares) asks only DNS, so Ray's C++ parts would
        # not find "head". The system's resolver reads /etc/hosts, as on a real network.
        env["GRPC_DNS_RESOLVER"] = "native"
        env.pop("RAY_ADDRESS", None)
        env.update(extra or {})
        return env

    def run(
        self, argv: Sequence[str], *, check: bool = True, timeout: float = 180,
        env: dict[str, str] | None = None, user: str | None = None,
    ) -> subprocess.CompletedProcess[str]:  # fmt: skip
        """Run ``argv`` on this host to its end; its output is returned (and shown on failure)."""
        done = subprocess.run(
            self.command(_as_user(user, argv)), capture_output=True, text=True, timeout=timeout,
            env=self.env(env), stdin=subprocess.DEVNULL,
        )  # fmt: skip
        if check and done.returncode != 0:
            raise AssertionError(
                f"on {self.name}: {' '.join(argv)} exited {done.returncode}\n"
                f"stdout:\n{done.stdout}\nstderr:\n{done.stderr}"
            )
        return done

    def popen(
        self, argv: Sequence[str], *, log: Path, env: dict[str, str] | None = None,
        user: str | None = None,
    ) -> subprocess.Popen[str]:  # fmt: skip
        """Start ``argv`` on this host in the background, its output going to ``log`` (which
        :meth:`Network.wait_for` shows when a wait on it fails)."""
        with open(log, "w") as out:
            proc = subprocess.Popen(
                self.command(_as_user(user, argv)), stdout=out, stderr=subprocess.STDOUT, text=True,
                env=self.env(env), stdin=subprocess.DEVNULL, start_new_session=True,
            )  # fmt: skip
        self.network.processes.append(proc)
        self.network.logs[proc.pid] = (f"`{shlex.join(argv)}` on {self.name}", log)
        return proc

    def link(self, up: bool) -> None:
        """Plug this host's cable into the switch, or pull it out (its switch port goes
        down: packets to and from it are lost, as with a pulled cable; nothing on the host
        is told)."""
        _ip("-n", self.network.switch, "link", "set", self.port, "up" if up else "down")

    def pids(self) -> list[int]:
        """Every process in this host's network namespace."""
        done = subprocess.run(
            ["ip", "netns", "pids", self.netns], capture_output=True, text=True, check=False
        )
        return [int(p) for p in done.stdout.split()]

    def kill_all(self) -> None:
        """SIGKILL every process of this host (its holder last)."""
        for pid in self.pids():
            if self._holder is not None and pid == self._holder.pid:
                continue
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        if self._holder is not None:
            self._holder.kill()
            self._holder.wait()
            for stream in (self._holder.stdout, self._holder.stderr):
                if stream is not None:
                    stream.close()
            self._holder = None


class Network:
    """A switch and its hosts (see the module docstring). Use as a context manager: every
    host, process and namespace is gone when the block ends, however it ends."""

    def __init__(
        self, names: Sequence[str], subnet: str = "10.213.77", own_pids: bool = True,
        private_tmp: bool = True,
    ):  # fmt: skip
        self.own_pids = own_pids
        self.private_tmp = private_tmp
        self.unshare = ["unshare", "--mount", "--uts", "--propagation", "private"]
        if own_pids:
            self.unshare += ["--pid", "--fork", "--mount-proc"]
        self.prefix = f"evp{os.getpid()}n{next(_NETWORKS)}"
        self.switch = f"{self.prefix}-sw"
        self.subnet = subnet
        self.ns_created: list[str] = []
        self.processes: list[subprocess.Popen[str]] = []
        self.logs: dict[int, tuple[str, Path]] = {}  # pid of a popen: (what it is, its log)
        self.hosts: dict[str, Host] = {}
        # The owner's pid is in the name from the start, so another test run's clean-up never
        # takes a folder being made for a live network.
        self._folder = Path(
            tempfile.mkdtemp(prefix=f"evoplat-hosts-{os.getpid()}-", dir="/var/tmp")
        )
        self._names = list(names)

    @property
    def shared(self) -> Path:
        """A folder every host sees at the same path (outside the hosts' private /tmp)."""
        return self._folder

    def __enter__(self) -> Network:
        try:
            self._start()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _start(self) -> None:
        remove_leftovers()
        self.ns_created.append(self.switch)
        _ip("netns", "add", self.switch)
        _ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
        _ip("-n", self.switch, "link", "set", "br0", "up")
        for index, name in enumerate(self._names, start=2):
            self.hosts[name] = Host(self, name, index, f"{self.subnet}.{index}")
        hosts_file = self._folder / "hosts"
        lines = ["127.0.0.1 localhost"]
        lines += [f"{h.address} {h.name}" for h in self.hosts.values()]
        hosts_file.write_text("\n".join(lines) + "\n")
        hosts_file.chmod(0o644)
        self._folder.chmod(0o755)
        for host in self.hosts.values():
            host._start(hosts_file)

    def __getitem__(self, name: str) -> Host:
        return self.hosts[name]

    def wait_for(
        self, what: str, condition: Callable[[], object], seconds: float = BACKSTOP, *,
        processes: Sequence[subprocess.Popen[str]] = (),
    ) -> None:  # fmt: skip
        """Wait until ``condition()`` is true (:func:`waiting.wait_until`). Fails at once when
        one of ``processes`` (started with :meth:`Host.popen`) has exited, naming it, and
        after ``seconds`` otherwise; either way with the last lines of each one's log."""
        try:
            wait_until(condition, what, seconds, processes=processes)
        except AssertionError as error:
            gone = [
                f"{self.logs[p.pid][0]} exited (code {p.returncode})"
                for p in processes
                if p.poll() is not None
            ]
            said = "; ".join(gone) + f", before {what}" if gone else str(error)
            for proc in processes:
                name, log = self.logs[proc.pid]
                said += f"\n--- the log of {name} ({log}) ends:\n{log_tail(log)}"
            raise (ProcessGone if gone else AssertionError)(said) from None

    def close(self) -> None:
        """Kill every process on every host, delete the namespaces and the shared folder."""
        for proc in self.processes:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(proc.pid, signal.SIGKILL)
        for host in self.hosts.values():
            host.kill_all()
        for proc in self.processes:
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=10)
        for ns in reversed(self.ns_created):
            subprocess.run(["ip", "netns", "delete", ns], capture_output=True, check=False)
        self.ns_created.clear()
        shutil.rmtree(self._folder, ignore_errors=True)


def remove_leftovers() -> None:
    """Remove the namespaces (and kill the processes) of networks whose test process is gone
    (killed before it could clean up): they would hold memory and addresses for ever."""
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, check=False)
    for line in listed.stdout.splitlines():
        name = line.split()[0] if line.split() else ""
        owner = re.fullmatch(r"evp(\d+)n\d+-.+", name)
        if owner is None or psutil.pid_exists(int(owner.group(1))):
            continue
        pids = subprocess.run(["ip", "netns", "pids", name], capture_output=True, text=True)
        for pid in pids.stdout.split():
            with contextlib.suppress(ProcessLookupError):
                os.kill(int(pid), signal.SIGKILL)
        subprocess.run(["ip", "netns", "delete", name], capture_output=True, check=False)
    for folder in Path("/var/tmp").glob("evoplat-hosts-*"):
        owner = re.fullmatch(r"evoplat-hosts-(\d+)-.+", folder.name)
        if owner is None or not psutil.pid_exists(int(owner.group(1))):
            shutil.rmtree(folder, ignore_errors=True)


@contextlib.contextmanager
def network(
    names: Sequence[str], own_pids: bool = True, private_tmp: bool = True
) -> Iterator[Network]:
    """A :class:`Network` of hosts ``names`` for the length of a ``with`` block (``own_pids``
    and ``private_tmp`` off only to show what goes wrong without them)."""
    with Network(names, own_pids=own_pids, private_tmp=private_tmp) as net:
        yield net
