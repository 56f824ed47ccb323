"""``delete``, ``rename`` and ``requeue``: managing the experiments in a run database.

Each is one transaction of the store, refused while a live driver holds a run of the
experiment (see :meth:`evoplat.store.Store.check_not_held`).
"""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING, Annotated

import typer

from evoplat._shell import shell_quote
from evoplat.cli._common import DbOption, cli_errors, db_hint, fail, open_db, out, plural

if TYPE_CHECKING:
    from evoplat.store import DeletedRows, SqlStore

# The store and the driver are imported by the commands that use them (a fast --help).

ExperimentArgument = Annotated[
    str,
    typer.Argument(help="The experiment's name or id (see: evoplat status).", show_default=False),
]


def _dead_holders(store: SqlStore, experiment_id: int) -> list[str]:
    """The drivers holding running runs of the experiment that are known to be dead (same
    host, process gone): their runs are not held by a live driver, lease or not."""
    from evoplat.driver import holder_is_dead

    running = store.runs(experiment_id, statuses=["running"])
    return sorted(
        {r.lease_owner for r in running if r.lease_owner and holder_is_dead(r.lease_owner)}
    )


def _named(name: str, experiment_id: int) -> str:
    return f'experiment "{name}" (id {experiment_id})'


def _count(n: int, noun: str) -> str:
    """``1 genome``, ``48,000 genomes``."""
    return f"{n:,} {noun}" if n == 1 else f"{n:,} {noun}s"


def _deleted_text(deleted: DeletedRows) -> str:
    parts = [
        _count(deleted.runs, "run"),
        _count(deleted.generations, "generation") + " (with their populations and fronts)",
        _count(deleted.genomes, "genome"),
        _count(deleted.checkpoints, "checkpoint"),
    ]
    if deleted.lineages:
        parts.append(_count(deleted.lineages, "lineage"))
    parts.append(_count(deleted.failures, "evaluation failure"))
    return ", ".join(parts)


@cli_errors
def delete(
    experiment: ExperimentArgument,
    db: DbOption = None,
    yes: Annotated[
        bool, typer.Option("--yes", "-y", help="Delete without asking for confirmation.")
    ] = False,
) -> None:
    """Delete an experiment with all its runs, genomes, generations and checkpoints.

    Asks first (on a terminal) unless --yes is given. Refused while a live driver holds one of
    its runs.
    """
    store = open_db(db, initialize=False)  # a mistyped --db must not create a database
    try:
        exp = store.experiment(experiment)
        dead = _dead_holders(store, exp.id)
        store.check_not_held(exp.id, dead_holders=dead)  # before asking: the answer is no use
        if not yes:
            runs = store.runs(exp.id)
            genomes = store.genome_count([r.id for r in runs])
            what = f"{_named(exp.name, exp.id)}: {_count(len(runs), 'run')}, " + _count(
                genomes, "genome"
            )
            if not sys.stdin.isatty():
                raise fail(
                    f"not on a terminal, so cannot ask before deleting {what}; to delete it, "
                    f"pass --yes: evoplat delete {shell_quote(exp.name)} --yes"
                    f"{db_hint(store, db)}"
                )
            if not typer.confirm(f"delete {what}?", default=False):
                raise fail("nothing deleted (the answer was no)", 1)
        deleted = store.delete_experiment(exp.id, dead_holders=dead)
        out.print(
            f"deleted {_named(deleted.name, deleted.experiment_id)} from {store.url}: "
            + _deleted_text(deleted),
            markup=False,
        )
    finally:
        store.close()


@cli_errors
def rename(
    experiment: ExperimentArgument,
    new_name: Annotated[str, typer.Argument(help="Its new name.", show_default=False)],
    db: DbOption = None,
) -> None:
    """Rename an experiment (its stored job then says the new name, as if submitted with --name).

    Refused while a live driver holds one of its runs, or if the name is taken.
    """
    store = open_db(db, initialize=False)
    try:
        exp = store.experiment(experiment)
        renamed = store.rename_experiment(
            exp.id, new_name, dead_holders=_dead_holders(store, exp.id)
        )
        if renamed.name == exp.name:
            out.print(f"{_named(exp.name, exp.id)} has that name already", markup=False)
            return
        out.print(
            f'renamed {_named(exp.name, exp.id)} to "{renamed.name}" in {store.url}', markup=False
        )
    finally:
        store.close()


@cli_errors
def requeue(
    experiment: ExperimentArgument,
    interrupted: Annotated[
        bool,
        typer.Option(
            "--interrupted",
            help="Requeue interrupted runs too (stopped, or whose driver died).",
        ),
    ] = False,
    db: DbOption = None,
) -> None:
    """Put an experiment's failed runs back in the queue, for evoplat work.

    Each continues from its last checkpoint (or starts again if it had none), with the same
    results as if it had never failed. Refused while a live driver holds one of its runs.
    """
    statuses = ("failed", "interrupted") if interrupted else ("failed",)
    store = open_db(db, initialize=False)
    try:
        exp = store.experiment(experiment)
        runs = store.requeue_runs(exp.id, statuses, dead_holders=_dead_holders(store, exp.id))
        if not runs:
            counts = store.run_counts(exp.id)
            have = ", ".join(f"{n} {s}" for s, n in sorted(counts.items())) or "no runs"
            out.print(
                f"nothing to requeue in {_named(exp.name, exp.id)}: {have}"
                + (
                    " (--interrupted requeues interrupted runs too)"
                    if counts.get("interrupted") and not interrupted
                    else ""
                ),
                markup=False,
            )
            return
        resumed = sum(1 for r in runs if r.generation is not None)
        how = []
        if resumed:
            how.append(
                f"{resumed} will continue from {'its' if resumed == 1 else 'their'} last checkpoint"
            )
        if len(runs) - resumed:
            how.append(f"{len(runs) - resumed} will start from the beginning")
        ids = ", ".join(str(r.id) for r in runs[:20]) + (", ..." if len(runs) > 20 else "")
        out.print(
            f"requeued {plural(len(runs), 'run')} of {_named(exp.name, exp.id)} "
            f"({'run' if len(runs) == 1 else 'runs'} {ids}): {', '.join(how)}",
            markup=False,
        )
        out.print(
            "work on them with: evoplat work --experiment "
            f"{shell_quote(exp.name)}{db_hint(store, db)}",
            markup=False,
        )
    finally:
        store.close()
