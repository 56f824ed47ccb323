"""The driver: claims runs, keeps the executor's workers busy, and is the only writer.

One driver works many runs at once. For each group of runs that evaluate alike it measures the
cost of a generation's evaluation and picks the unit of distribution (see
:mod:`evoplat.execution._plan`): several generations of several runs per task for cheap
families, chunks of one generation's evaluations for costly ones. Results are recorded one
generation per transaction, in generation order, under the run's lease; a lost lease stops the
work on that run at once.

Stopping (``stop()``, from SIGINT/SIGTERM in the CLI) abandons the work in flight - a
generation is either fully recorded or not at all - releases the leases and marks the runs
``interrupted``.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from evoplat.driver._claims import dead_holders, resume_states
from evoplat.driver._heartbeat import Heartbeat
from evoplat.driver._owner import Owner
from evoplat.driver._planning import PlanState, generation_seconds
from evoplat.driver._retry import next_step
from evoplat.driver._summary import Progress, Silent, WorkSummary
from evoplat.errors import EvoplatError, LeaseLostError
from evoplat.execution import (
    Chunk,
    EvaluationResult,
    Executor,
    GenomeFailure,
    Probe,
    RunProgram,
    RunState,
    Segment,
    SegmentResult,
    TaskFailed,
    Ticket,
    generations_for,
    make_plan,
)
from evoplat.jobs import EXECUTION_PARAMS, ExecutionSettings, ResolvedRun
from evoplat.records import FailureRecord, GenerationRecord, RunRecord
from evoplat.store import Store

log = logging.getLogger(__name__)


@dataclass
class _Active:
    resolved: ResolvedRun
    state: RunState
    program: RunProgram | None = None
    busy: bool = False
    # generation unit: the chunks of the current generation, and their failed attempts
    chunks: dict[int, list[Any] | None] = field(default_factory=dict)
    failures: list[GenomeFailure] = field(default_factory=list)

    @property
    def run(self) -> RunRecord:
        return self.resolved.run

    @property
    def key(self) -> tuple[Any, ...]:
        return self.resolved.key

    @property
    def execution(self) -> ExecutionSettings:
        return self.resolved.execution


DEFAULT_EXECUTION: dict[str, Any] = {spec.name: spec.default for spec in EXECUTION_PARAMS}
"""The ``[execution]`` settings of an experiment whose stored job has none (the job file
reference's defaults, from one place)."""
_RECLAIM_SECONDS = 5.0


class Driver:
    """Works runs from a store on an executor.

    Args:
        store: the run database (the driver is the only writer of the runs it holds).
        executor: where work units run.
        lease_seconds: a held run's lease; heartbeats renew it every third of that.
        max_active: at most this many runs are held at once (default: 128 per worker; cheap
            runs are advanced many per task, so holding many keeps evaluation batches large).
        execution: ``[execution]`` settings that override every experiment's own.
        progress: receives progress reports.
    """

    def __init__(
        self,
        store: Store,
        executor: Executor,
        *,
        lease_seconds: float = 60.0,
        max_active: int | None = None,
        execution: dict[str, Any] | None = None,
        progress: Progress | None = None,
        owner: Owner | None = None,
    ):
        if not (math.isfinite(lease_seconds) and lease_seconds > 0):
            # An infinite lease would never expire, and the heartbeat's timestamps overflow.
            raise ValueError(f"lease_seconds must be a positive finite number, not {lease_seconds}")
        self.store = store
        self.executor = executor
        self.owner = str(owner or Owner.this_process())
        self.lease_seconds = lease_seconds
        self.max_active = max_active or 128 * max(1, executor.workers)
        self.execution_overrides = dict(execution or {})
        self._experiment_execution: dict[int, ExecutionSettings] = {}
        self.progress: Progress = progress or Silent()
        self._stop = threading.Event()
        self._active: dict[int, _Active] = {}
        self._plans: dict[tuple[Any, ...], PlanState] = {}
        self._tickets: list[Ticket] = []

    def stop(self) -> None:
        """Ask :meth:`work` to stop soon (safe from a signal handler or another thread)."""
        self._stop.set()

    # -- the loop ----------------------------------------------------------------------------

    def work(
        self,
        *,
        experiment_id: int | None = None,
        statuses: Sequence[str] = ("queued",),
        expired: bool = True,
        max_runs: int | None = None,
    ) -> WorkSummary:
        """Claim runs and work them until none is left (or :meth:`stop`).

        Claims runs with one of ``statuses`` (of one experiment, if given), runs whose lease
        expired (``expired``), and runs whose holder is known to be dead (same host, process
        gone), and resumes each from its checkpoint.
        """
        summary = WorkSummary()
        start = time.perf_counter()
        heartbeat = Heartbeat(
            self.store, self.owner, self.lease_seconds, lambda: list(self._active)
        )
        heartbeat.start()
        claimed_total = 0
        # With room, look for claimable runs again now and then (a claim is a write), and at
        # least twice per lease, so that an expired lease is noticed soon after it expires.
        reclaim_seconds = min(_RECLAIM_SECONDS, self.lease_seconds / 2)
        try:
            last_empty_claim = -math.inf
            while not self._stop.is_set():
                room = self.max_active - len(self._active)
                if max_runs is not None:
                    room = min(room, max_runs - claimed_total)
                if room > 0 and time.monotonic() - last_empty_claim > reclaim_seconds:
                    got = self._claim(
                        room, experiment_id=experiment_id, statuses=statuses, expired=expired
                    )
                    claimed_total += got
                    if got == 0:
                        last_empty_claim = time.monotonic()
                if not self._active:
                    break
                for run_id in heartbeat.take_lost():
                    self._drop(run_id, summary, "lost")
                self._schedule(summary)
                if not self._tickets:
                    continue
                done = self.executor.wait(self._tickets, timeout=0.25)
                for ticket in done:
                    self._tickets.remove(ticket)
                    self._handle(ticket, summary)
                    if self._stop.is_set():
                        break
        except BaseException:
            self._abandon(summary)
            raise
        finally:
            heartbeat.stop()
            summary.seconds = time.perf_counter() - start
        if self._stop.is_set():
            summary.stopped = True
            self._abandon(summary)
        return summary

    def _abandon(self, summary: WorkSummary) -> None:
        """Give back every held run as ``interrupted``; nothing half-written exists."""
        self.executor.cancel(self._tickets)
        self._tickets = []
        held = list(self._active)
        self._active.clear()
        if held:
            try:
                self.store.release_runs(self.owner, held, "interrupted")
            except EvoplatError as exc:
                log.warning("could not release runs %s: %s", held, exc)
            summary.interrupted.extend(held)
            for run_id in held:
                self.progress.finished(run_id, "interrupted")

    # -- claiming ----------------------------------------------------------------------------

    def _claim(
        self,
        room: int,
        *,
        experiment_id: int | None,
        statuses: Sequence[str],
        expired: bool,
    ) -> int:
        runs = self.store.claim_runs(
            self.owner,
            limit=room,
            lease_seconds=self.lease_seconds,
            statuses=statuses,
            experiment_id=experiment_id,
            expired=expired,
            takeover=dead_holders(self.store, self.owner, experiment_id),
        )
        if not runs:
            return 0
        claimed = resume_states(self.store, self.owner, runs, self._execution_of)
        self.progress.claimed(runs)
        for r, state in claimed:
            self._active[r.run.id] = _Active(r, state)
        return len(runs)

    def _execution_of(self, experiment_id: int) -> ExecutionSettings:
        if experiment_id not in self._experiment_execution:
            spec = self.store.experiment(experiment_id).spec
            self._experiment_execution[experiment_id] = ExecutionSettings.of(
                spec.get("execution"), self.execution_overrides
            )
        return self._experiment_execution[experiment_id]

    # -- scheduling --------------------------------------------------------------------------

    def _schedule(self, summary: WorkSummary) -> None:
        idle: dict[tuple[Any, ...], list[_Active]] = {}
        for active in list(self._active.values()):
            if active.busy:
                continue
            if active.state.finished and active.program is None:
                self._finish(active.run.id, summary)
                continue
            idle.setdefault(active.key, []).append(active)
        for key, group in idle.items():
            state = self._plan(key, group)
            if state is None:
                continue
            if state.plan.unit == "segment":
                per = state.plan.runs_per_task
                for i in range(0, len(group), per):
                    part = group[i : i + per]
                    self._submit_segment(part, state.generations_per_task, attempt=1)
            else:
                for active in group:
                    self._submit_generation(active, state, summary)

    def _plan(self, key: tuple[Any, ...], group: list[_Active]) -> PlanState | None:
        if key in self._plans:
            return self._plans[key]
        first = group[0].resolved
        setup, fparams, population = first.setup, first.family_params, first.population
        execution = first.execution
        requested = execution.unit
        if requested == "segment":
            seconds = 0.0
        else:
            measured = generation_seconds(
                self.executor, Probe(setup.family, fparams, population), self._stop
            )
            if measured is None:
                return None
            seconds = measured
        runs_in_key = sum(1 for a in self._active.values() if a.key == key)
        plan = make_plan(
            requested=requested,
            generation_seconds=seconds,
            population=population,
            runs=runs_in_key,
            workers=self.executor.workers,
            task_seconds=execution.task_seconds,
        )
        self.progress.planned(f"{setup.family}: {plan.describe()} on {self.executor.description}")
        state = PlanState(
            plan, plan.generations_per_task, setup.family, fparams, execution.task_seconds
        )
        self._plans[key] = state
        return state

    def _submit_segment(
        self, group: list[_Active], generations: int, attempt: int, faults: int = 0
    ) -> None:
        for a in group:
            a.busy = True
        ticket = Ticket(
            Segment(
                tuple(a.state for a in group),
                generations,
                group[0].execution.cache,
                group[0].execution.max_attempts,
            ),
            attempt=attempt,
            faults=faults,
            stop=self._stop.is_set,
        )
        self._tickets.append(self.executor.submit(ticket))

    def _submit_generation(self, active: _Active, state: PlanState, summary: WorkSummary) -> None:
        if active.program is None:
            active.program = RunProgram.build(active.state)
        program = active.program
        if program.finished:
            active.program = None
            active.state = program.run_state()
            return
        program.ask()
        data = program.asked_data()
        chunk = state.plan.chunk
        active.chunks = {}
        active.failures = []
        active.busy = True
        for index, start in enumerate(range(0, len(data), chunk)):
            active.chunks[index] = None
            ticket = Ticket(
                Chunk(
                    state.family,
                    state.params,
                    tuple(data[start : start + chunk]),
                    active.execution.cache,
                    active.execution.max_attempts,
                    run_id=active.run.id,
                    generation=program.generation,
                    index=index,
                    start=start,
                ),
                stop=self._stop.is_set,
            )
            self._tickets.append(self.executor.submit(ticket))
        if not data:  # nothing to evaluate (the front filled the population)
            self._tell(active, [], summary)

    # -- results -----------------------------------------------------------------------------

    def _handle(self, ticket: Ticket, summary: WorkSummary) -> None:
        try:
            value = self.executor.result(ticket)
        except TaskFailed as exc:
            self._failed(ticket, exc, summary)
            return
        summary.tasks += 1
        unit = ticket.unit
        if isinstance(unit, Segment) and value:
            summary.task_seconds += value[0].seconds
            summary.evaluations += value[0].evaluated
            summary.cache_hits += value[0].genomes - value[0].evaluated
            self._segment_done(value, summary)
        elif isinstance(unit, Chunk):
            summary.task_seconds += value.seconds
            summary.evaluations += value.evaluated
            summary.cache_hits += len(value.metrics) - value.evaluated
            self._chunk_done(unit, value, summary)

    def _segment_done(self, results: list[SegmentResult], summary: WorkSummary) -> None:
        mine = [r for r in results if r.run_id in self._active]
        if not mine:
            return
        # Keep the workers busy: send the next segment before recording this one.
        key = self._active[mine[0].run_id].key
        state = self._plans[key]
        done_gens = sum(len(r.records) for r in mine)
        if done_gens and results[0].seconds > 0:
            per_run_gen = results[0].seconds / done_gens
            state.generations_per_task = generations_for(
                state.task_seconds, per_run_gen * state.plan.runs_per_task
            )
        following = []
        for r in mine:
            active = self._active[r.run_id]
            active.state = r.state
            if not r.state.finished:
                following.append(active)
        if following and not self._stop.is_set():
            self._submit_segment(following, state.generations_per_task, attempt=1)
        for r in mine:
            held = self._active.get(r.run_id)
            if held is None:
                continue
            for record in r.records:
                if not self._record(held, record, summary):
                    break
            else:
                if r.state.finished:
                    self._finish(r.run_id, summary)

    def _chunk_done(self, chunk: Chunk, result: EvaluationResult, summary: WorkSummary) -> None:
        active = self._active.get(chunk.run_id)
        if (
            active is None
            or active.program is None
            or active.program.generation != chunk.generation
        ):
            return
        active.chunks[chunk.index] = result.metrics
        active.failures.extend(
            f if f.position is None else replace(f, position=f.position + chunk.start)
            for f in result.failures
        )
        if any(v is None for v in active.chunks.values()):
            return
        metrics = [m for i in sorted(active.chunks) for m in (active.chunks[i] or [])]
        self._tell(active, metrics, summary)

    def _tell(self, active: _Active, metrics: list[Any], summary: WorkSummary) -> None:
        program = active.program
        assert program is not None
        record = program.tell(metrics, active.failures)
        active.chunks = {}
        active.failures = []
        if not self._record(active, record, summary):
            return
        active.busy = False
        active.state = program.run_state()
        if program.finished:
            active.program = None
            self._finish(active.run.id, summary)

    def _record(self, active: _Active, record: GenerationRecord, summary: WorkSummary) -> bool:
        start = time.perf_counter()
        try:
            self.store.record_generation(self.owner, record, self.lease_seconds)
        except LeaseLostError as exc:
            log.warning("%s", exc)
            self._drop(active.run.id, summary, "lost")
            return False
        finally:
            summary.record_seconds += time.perf_counter() - start
        summary.generations += 1
        summary.genomes += len(record.genome_rows)
        self.progress.recorded(record, active.run.generations)
        return True

    def _finish(self, run_id: int, summary: WorkSummary) -> None:
        self.store.finish_run(self.owner, run_id)
        self._active.pop(run_id, None)
        summary.finished.append(run_id)
        self.progress.finished(run_id, "finished")

    def _drop(self, run_id: int, summary: WorkSummary, why: str) -> None:
        if self._active.pop(run_id, None) is not None:
            summary.lost.append(run_id)
            self.progress.finished(run_id, why)
            # If the row still names this driver (its generation out of step, say), give it
            # back: a run this driver no longer works must not look held by a live driver.
            try:
                self.store.release_runs(self.owner, [run_id], "interrupted")
            except EvoplatError as exc:
                log.warning("could not release run %s: %s", run_id, exc)

    def _failed(self, ticket: Ticket, exc: TaskFailed, summary: WorkSummary) -> None:
        unit = ticket.unit
        if isinstance(unit, Segment):
            run_ids = [r for r in unit.run_ids if r in self._active]
            generation = {r: self._active[r].state.next_generation for r in run_ids}
            failures = [
                FailureRecord(r, generation[r], None, ticket.attempt, exc.worker, exc.error)
                for r in run_ids
            ]
        elif isinstance(unit, Chunk):
            run_ids = [unit.run_id] if unit.run_id in self._active else []
            failures = [
                FailureRecord(
                    unit.run_id, unit.generation, None, ticket.attempt, exc.worker, exc.error
                )
            ]
        else:  # a probe's failure is handled where it is waited for
            return
        if not run_ids:
            return
        max_attempts = self._active[run_ids[0]].execution.max_attempts
        self.store.record_failures(failures)
        what = "a worker died" if exc.system else "the work raised"
        log.warning("task failed (attempt %d, %s): %s", ticket.attempt, what, exc.error)
        step, faults = next_step(ticket, exc, max_attempts, runs=len(run_ids))
        if step == "retry":
            retry = Ticket(unit, ticket.attempt + 1, faults, stop=ticket.stop)
            self._tickets.append(self.executor.submit(retry))
            return
        if step == "split":
            assert isinstance(unit, Segment)
            for r in run_ids:
                active = self._active[r]
                self._submit_segment(
                    [active], unit.generations, attempt=ticket.attempt + 1, faults=max_attempts - 1
                )
            return
        for r in run_ids:
            message = f"evaluation failed {ticket.attempt} times: {exc.error}"
            self.store.fail_run(self.owner, r, message)
            self._active.pop(r, None)
            summary.failed.append(r)
            self.progress.finished(r, "failed")
