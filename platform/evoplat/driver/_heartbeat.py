"""A background thread that renews the leases of the runs a driver holds."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from evoplat.errors import EvoplatError
from evoplat.store import Store

log = logging.getLogger(__name__)


class Heartbeat:
    """Renews leases every ``lease_seconds / 3``; remembers runs whose lease was lost."""

    def __init__(
        self, store: Store, owner: str, lease_seconds: float, held: Callable[[], list[int]]
    ):
        self._store = store
        self._owner = owner
        self._lease = lease_seconds
        self._held = held
        self._stop = threading.Event()
        self._lost: set[int] = set()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._loop, name="evoplat-heartbeat", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)

    def take_lost(self) -> set[int]:
        """Runs whose lease another driver now holds (cleared by reading)."""
        with self._lock:
            lost, self._lost = self._lost, set()
        return lost

    def beat(self) -> None:
        """Renew now."""
        ids = self._held()
        if not ids:
            return
        kept = self._store.renew_leases(self._owner, ids, self._lease)
        lost = set(ids) - kept
        if lost:
            with self._lock:
                self._lost |= lost

    def _loop(self) -> None:
        while not self._stop.wait(self._lease / 3):
            try:
                self.beat()
            except EvoplatError as exc:  # the database is down: try again at the next beat
                log.warning("heartbeat failed: %s", exc)
