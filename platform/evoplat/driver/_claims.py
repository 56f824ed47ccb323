"""Claiming runs: whose holders are dead, and turning claimed runs into resumable state."""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence

from evoplat.algorithms import load_algorithm
from evoplat.driver._owner import holder_is_dead
from evoplat.errors import EvoplatError
from evoplat.execution import RunState
from evoplat.families import decode_stored
from evoplat.jobs import ExecutionSettings, ResolvedRun
from evoplat.records import Checkpoint, RunRecord
from evoplat.store import Store

log = logging.getLogger(__name__)


def dead_holders(store: Store, owner: str, experiment_id: int | None) -> list[str]:
    """The other drivers holding ``running`` runs that are known to be dead (same host name,
    boot and pid namespace as this process, and their process gone: see
    :func:`holder_is_dead`): their runs may be taken over at once, without waiting for the
    lease."""
    running = store.runs(experiment_id, statuses=["running"])
    return sorted(
        {
            r.lease_owner
            for r in running
            if r.lease_owner and r.lease_owner != owner and holder_is_dead(r.lease_owner)
        }
    )


def resume_states(
    store: Store,
    owner: str,
    runs: Sequence[RunRecord],
    execution_of: Callable[[int], ExecutionSettings],
) -> list[tuple[ResolvedRun, RunState]]:
    """Each claimed run resolved, with the state it continues from (its last checkpoint and
    the genomes that checkpoint needs).

    If any of them cannot be resumed (a corrupt checkpoint genome, say), every claim is undone,
    leaving the runs exactly as they were, and the error is raised: nothing is worked.
    """
    try:
        resolved = [ResolvedRun.of(run, execution_of(run.experiment_id)) for run in runs]
        return [(r, run_state(store, r)) for r in resolved]
    except BaseException:
        for run in runs:
            try:
                store.undo_claim(owner, run)
            except EvoplatError as exc:
                log.warning("could not give back run %s: %s", run.id, exc)
        raise


def run_state(store: Store, resolved: ResolvedRun) -> RunState:
    """The run's state at its last recorded generation (no checkpoint: a new run)."""
    setup, run_id = resolved.setup, resolved.run.id
    cp = store.checkpoint(run_id)
    if cp is None:
        return RunState(setup, None)
    needed = load_algorithm(setup.algorithm).required_members(cp.state)
    members = tuple(store.genomes(run_id, needed))
    for member in members:  # a genome that cannot be decoded stops the resume here
        decode_stored(
            resolved.family,
            member.data,
            resolved.family_params,
            url=store.url,
            run_id=run_id,
            genome_id=member.genome_id,
        )
    return RunState(setup, Checkpoint(run_id, cp.generation, cp.state, members))
