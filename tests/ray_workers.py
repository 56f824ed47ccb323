"""Ray worker processes that the disturbance tests kill: which of them run an evoplat task now,
and how to catch one in the middle of its task so that killing it loses that task for certain.

A Ray worker's process title names what it does: ``ray::_advance`` and ``ray::_evaluate``
while it runs an evoplat work unit (the task functions of evoplat.execution._ray),
``ray::IDLE`` between tasks, ``ray::_probe`` while it measures a cost (a probe's loss is
retried by Ray and changes nothing, so it does not count). Ray sets the title when a task
starts and resets it only after the task's outputs are stored, and the reply that hands them to
the driver goes out after that: a worker *stopped* (SIGSTOP) while its title names a task has
not delivered that task's result, and cannot deliver it while it stays stopped.
"""

from __future__ import annotations

import contextlib
import subprocess
from collections.abc import Callable, Iterable
from pathlib import Path

import psutil

from waiting import wait_until

TASK_TITLES = ("ray::_advance", "ray::_evaluate")
"""How the title of a Ray worker that runs an evoplat work unit begins."""


def _process(process: psutil.Process | int) -> psutil.Process | None:
    """``process`` as a :class:`psutil.Process` (``None`` for a pid that is gone)."""
    if isinstance(process, psutil.Process):
        return process
    try:
        return psutil.Process(process)
    except psutil.Error:
        return None


def runs_a_task(process: psutil.Process) -> bool:
    """Whether ``process`` is a Ray worker running an evoplat work unit now (a process that is
    gone, or whose title cannot be read, is not)."""
    try:
        return " ".join(process.cmdline()).startswith(TASK_TITLES)
    except psutil.Error:
        return False


def busy_ray_workers(processes: Iterable[psutil.Process | int]) -> list[psutil.Process]:
    """The Ray workers among ``processes`` (processes or pids: a driver's descendants, a Ray
    node's, every process of a host) that are running an evoplat work unit now."""
    found = []
    for given in processes:
        process = _process(given)
        if process is not None and runs_a_task(process):
            found.append(process)
    return found


def descendants(process: psutil.Process | int) -> list[psutil.Process]:
    """Every process below ``process`` (none when it is gone): for a driver that started its
    own local Ray, its Ray processes, the workers among them."""
    found = _process(process)
    if found is None:
        return []
    try:
        return list(found.children(recursive=True))
    except psutil.Error:
        return []


def stop_a_busy_worker(processes: Iterable[psutil.Process | int]) -> psutil.Process | None:
    """Stop (SIGSTOP) a Ray worker among ``processes`` that runs an evoplat work unit, and
    return it if it still runs one once stopped: its task's result is not delivered, so a
    kill now loses that task for certain, and until then the task's runs cannot end. A worker
    whose task ended just before it stopped is let go on (SIGCONT); ``None`` when no worker
    was stopped in a task."""
    for worker in busy_ray_workers(processes):
        try:
            worker.suspend()
        except psutil.Error:
            continue
        if runs_a_task(worker):
            return worker
        with contextlib.suppress(psutil.Error):
            worker.resume()
    return None


def gone(process: psutil.Process) -> bool:
    """Whether ``process`` has exited (a zombie not yet reaped by its parent has)."""
    try:
        return process.status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


def kill(worker: psutil.Process) -> None:
    """SIGKILL ``worker`` (stopped or not) and wait until it has exited: a dying process keeps
    its title for a while, and looked at again before it is gone it would pass for busy."""
    with contextlib.suppress(psutil.NoSuchProcess):
        worker.kill()
    wait_until(lambda: gone(worker), f"the killed Ray worker {worker.pid} to exit")


def hold_a_busy_worker(
    candidates: Callable[[], Iterable[psutil.Process | int]],
    what: str,
    *,
    processes: Iterable[subprocess.Popen[bytes] | subprocess.Popen[str] | int] = (),
    log: Path | None = None,
    interval: float = 0.01,
) -> psutil.Process:
    """Wait until a Ray worker among ``candidates()`` runs an evoplat work unit, and return it
    stopped in that task (see :func:`stop_a_busy_worker`): the caller kills it (:func:`kill`)
    or lets it go on. The wait fails as :func:`waiting.wait_until` does: at once when one of
    ``processes`` (the driver) exits first, naming ``what``. It looks every ``interval``
    seconds: tasks may be short, and a look costs a few reads of /proc."""
    held: list[psutil.Process] = []

    def stopped_one() -> bool:
        worker = stop_a_busy_worker(candidates())
        if worker is not None:
            held.append(worker)
        return worker is not None

    wait_until(stopped_one, what, processes=processes, log=log, interval=interval)
    return held[0]
