"""Replays on request. Each one simulates for seconds, in the thread that serves the request,
so the dashboard bounds them: at most :data:`AT_ONCE` requests replay at a time (one
simulating, the others waiting for it: a process's simulator is shared), a busier server
answers 503 at once rather than queueing CPU without bound, a simulation longer than
:data:`MOST_STEPS` physics steps is left to ``evoplat replay``, and the last pages are kept
(:data:`CACHE_BYTES`), so that asking again costs nothing."""

from __future__ import annotations

import hashlib
import json
import threading
from collections import OrderedDict
from collections.abc import Callable, Mapping
from typing import Any

from starlette.responses import HTMLResponse, PlainTextResponse, Response

from evoplat.errors import NotFoundError
from evoplat.jobs import ResolvedRun
from evoplat.records import GenomeRecord, RunRecord

AT_ONCE = 2
"""At most this many replay requests at a time (simulating or waiting for the simulator)."""

MOST_STEPS = 10_400
"""The most physics steps (``steps`` x ``substeps``) a replay on request simulates: five times
the dissertation's 1040 x 2, whose replay takes about 3 s and makes a 6 MB page (ten times
took 23 s and 14 MB on a developer's machine)."""

CACHE_BYTES = 100_000_000
"""The replay pages kept, the most recently asked for first, up to this many bytes in all (a
page of the dissertation's 1040 steps weighs about 6 MB, plotly.js included)."""


def physics_steps(run: RunRecord) -> int:
    """The physics steps a replay of ``run`` simulates: its family's ``steps`` times
    ``substeps`` (the parameters of the simulated family, assembly; 0 for a family without
    ``steps``)."""
    params = ResolvedRun.of(run).family_params
    steps, substeps = params.get("steps", 0), params.get("substeps", 1)
    if not isinstance(steps, int) or not isinstance(substeps, int):
        return 0
    return steps * substeps


def replay_key(run: RunRecord, record: GenomeRecord, lineage: Mapping[str, Any] | None) -> str:
    """A digest of everything a replay page is made from (the run's name and parameters, the
    genome's bytes, birth, operator and recorded metrics, its lineage): equal digests, equal
    pages, so a database changed or replaced under the dashboard never gets an old page."""
    made_of = [
        run.id,
        run.experiment,
        run.params,
        record.genome_id,
        record.birth_generation,
        record.operator,
        record.metrics,
        record.data.hex(),
        lineage,
    ]
    text = json.dumps(made_of, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()


class Replays:
    """The dashboard's replays: bounded, one simulation at a time, and cached."""

    def __init__(
        self,
        *,
        at_once: int = AT_ONCE,
        most_steps: int = MOST_STEPS,
        cache_bytes: int = CACHE_BYTES,
    ) -> None:
        self._slots = threading.BoundedSemaphore(at_once)
        self._at_once = at_once
        self._most_steps = most_steps
        self._simulating = threading.Lock()
        self._cache: OrderedDict[str, str] = OrderedDict()
        self._cache_bytes = cache_bytes
        self._cached_bytes = 0
        self._cache_lock = threading.Lock()

    def answer(
        self,
        run: RunRecord,
        record: GenomeRecord,
        lineage: Mapping[str, Any] | None,
        make: Callable[[], str | None],
    ) -> Response:
        """The replay page of ``record`` (``make`` simulates it), or a one-line 503 when
        :data:`AT_ONCE` replays are under way, or a one-line 422 for a simulation longer than
        the dashboard replays on request.

        Raises:
            NotFoundError: the run's family has no replay.
        """
        if not ResolvedRun.of(run).family.replayable:
            raise NotFoundError(f"run {run.id}'s family has no replay")
        command = f"evoplat replay {record.genome_id} --run {run.id}"
        steps = physics_steps(run)
        if steps > self._most_steps:
            return PlainTextResponse(
                f"422: run {run.id} simulates {steps} physics steps; the dashboard replays at "
                f"most {self._most_steps} on request (write the page with: {command})\n",
                status_code=422,
            )
        key = replay_key(run, record, lineage)
        page = self._cached(key)
        if page is not None:
            return HTMLResponse(page)
        if not self._slots.acquire(blocking=False):
            return PlainTextResponse(
                f"503: the dashboard is busy replaying (at most {self._at_once} at a time); ask "
                f"again in a few seconds (or write the page with: {command})\n",
                status_code=503,
                headers={"retry-after": "5"},
            )
        try:
            with self._simulating:
                page = self._cached(key)  # replayed while this request waited
                if page is None:
                    page = make()
                    if page is None:
                        raise NotFoundError(f"run {run.id}'s family has no replay")
                    self._keep(key, page)
        finally:
            self._slots.release()
        return HTMLResponse(page)

    def _cached(self, key: str) -> str | None:
        with self._cache_lock:
            page = self._cache.get(key)
            if page is not None:
                self._cache.move_to_end(key)
            return page

    def _keep(self, key: str, page: str) -> None:
        size = len(page)
        if size > self._cache_bytes:
            return
        with self._cache_lock:
            if key in self._cache:
                return
            self._cache[key] = page
            self._cached_bytes += size
            while self._cached_bytes > self._cache_bytes:
                _, old = self._cache.popitem(last=False)
                self._cached_bytes -= len(old)
