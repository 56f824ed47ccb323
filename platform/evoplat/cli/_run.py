"""``run``, ``submit``, ``work`` and ``resume``: queue jobs and work the queue."""

from __future__ import annotations

import json
import re
import signal
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from evoplat._shell import shell_quote
from evoplat.cli._common import (
    DbOption,
    InlineOption,
    LeaseOption,
    NameOption,
    QuietOption,
    RayAddressOption,
    WorkersOption,
    by_status,
    cli_errors,
    db_hint,
    err,
    fail,
    open_db,
    out,
    plural,
    stop_on_signals,
)

if TYPE_CHECKING:
    from evoplat.driver import WorkSummary
    from evoplat.execution import Executor
    from evoplat.records import ExperimentRecord
    from evoplat.store import SqlStore

# The driver, Ray and the store are imported by the commands that use them (a fast --help).

JobArgument = Annotated[
    Path, typer.Argument(help="The job file (TOML; see docs/job-files.md).", show_default=False)
]
SetOption = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        help="Override a job-file key, e.g. --set family.segments=5 (repeatable).",
        show_default=False,
    ),
]


HoldOption = Annotated[
    int | None,
    typer.Option(
        "--max-held",
        min=1,
        help="Hold at most this many runs at once (default: 128 per worker). Lower it when "
        "several drivers share one queue, so that each takes a share.",
        show_default=False,
    ),
]


@dataclass(frozen=True)
class _Where:
    """Where the work runs: in this process (``--inline``) or on Ray (local, or at
    ``--ray-address``), checked once."""

    inline: bool
    ray_address: str | None
    workers: int | None

    @classmethod
    def of(cls, inline: bool, ray_address: str | None, workers: int | None) -> _Where:
        if inline and ray_address:
            raise fail("--inline and --ray-address exclude each other")
        return cls(inline, ray_address, workers)

    def executor(self) -> Executor:
        from evoplat.execution import InlineExecutor, ray_executor

        return InlineExecutor() if self.inline else ray_executor(self.ray_address, self.workers)


def _claimable(store: SqlStore, experiment_id: int | None, statuses: tuple[str, ...]) -> int:
    """Runs a driver could take now: with one of ``statuses``, or held by a dead driver."""
    from evoplat.cli._status import effective_status

    runs = store.runs(experiment_id)
    now = store.clock()
    return sum(
        1
        for r in runs
        if r.status in statuses or (r.status == "running" and effective_status(r, now) != "running")
    )


def _given_up(store: SqlStore, summary: WorkSummary) -> list[int]:
    """The runs this driver stopped working (its lease lost) that nobody works on now: each
    makes the command fail. A run another live driver took over, or finished, does not."""
    from evoplat.cli._status import effective_status

    if not summary.lost:
        return []
    now = store.clock()
    left = []
    for run_id in sorted(set(summary.lost)):
        status = effective_status(store.run(run_id), now)
        if status not in ("running", "finished", "failed"):
            left.append(run_id)
    return left


def _maybe_executor(
    store: SqlStore,
    experiment: ExperimentRecord | None,
    statuses: tuple[str, ...],
    where: _Where,
) -> Executor | None:
    """An executor if there are runs to claim (Ray is not started for nothing)."""
    if _claimable(store, experiment.id if experiment else None, statuses) == 0:
        return None
    return where.executor()


def _drive(
    store: SqlStore,
    executor: Executor | None,
    *,
    db: str | None,
    experiment_id: int | None,
    statuses: tuple[str, ...],
    quiet: bool,
    lease_seconds: float,
    max_held: int | None = None,
) -> WorkSummary:
    """Work the claimable runs on ``executor`` (``None``: there is nothing to do)."""
    from evoplat.cli._progress import DriverProgress
    from evoplat.driver import Driver, WorkSummary

    if executor is None:
        return WorkSummary()
    try:
        progress = DriverProgress(enabled=not quiet)
        driver = Driver(
            store,
            executor,
            lease_seconds=lease_seconds,
            max_active=max_held,
            progress=progress,
        )
        with stop_on_signals(driver.stop) as received, progress:
            summary = driver.work(experiment_id=experiment_id, statuses=statuses)
    finally:
        executor.close()
    if summary.stopped:
        code = 143 if received and received[0] == signal.SIGTERM else 130
        err.print(
            f"stopped: {len(summary.interrupted)} runs interrupted, {len(summary.finished)} "
            f"finished; continue with: evoplat resume{db_hint(store, db)}",
            markup=False,
        )
        raise typer.Exit(code)
    if summary.failed:
        err.print(
            f"{plural(len(summary.failed), 'run')} failed "
            f"(see: evoplat status{db_hint(store, db)})",
            markup=False,
        )
    given_up = _given_up(store, summary)
    if given_up:
        err.print(
            f"{plural(len(given_up), 'run')} this driver had to give up "
            f"({', '.join(map(str, given_up))}) are unfinished; continue with: evoplat resume"
            f"{db_hint(store, db)}",
            markup=False,
        )
    summary.given_up = given_up
    return summary


def _report(
    summary: WorkSummary, store: SqlStore, db: str | None, experiment: ExperimentRecord | None
) -> None:
    from evoplat.cli._report import default_report_name
    from evoplat.jobs import ResolvedRun

    if summary.generations or summary.finished:
        rate = summary.genomes / summary.seconds if summary.seconds > 0 else 0.0
        out.print(
            f"worked {plural(len(summary.finished), 'run')} to the end in "
            f"{summary.seconds:.1f} s: {summary.generations} generations, {summary.genomes} "
            "genomes recorded "
            f"({rate:,.0f} genomes/s)",
            markup=False,
        )
    out.print(f"results: {store.url}", markup=False)
    if experiment is None:
        return
    hint = db_hint(store, db)
    where = store.url.removeprefix("sqlite:///") if store.is_sqlite else store.url
    out.print("look at them:", markup=False)
    out.print(f"  evoplat status{hint}", markup=False)
    first = store.runs(experiment.id)
    if first:
        out.print(f"  evoplat show {first[0].id}{hint}", markup=False)
    name = experiment.name
    out.print(
        f"  evoplat export {shell_quote(name)} --out {shell_quote(export_folder(name))}{hint}",
        markup=False,
    )
    page = default_report_name(name)
    out.print(f"  evoplat report {shell_quote(name)} --out {shell_quote(page)}{hint}", markup=False)
    if "***" in store.url and hint:
        out.print(
            "  (the password is not shown: give your --db URL, or set EVOPLAT_DB)", markup=False
        )
    metric = f"best_{ResolvedRun.of(first[0]).primary}" if first else "best_error"
    # JSON string literals are Python string literals: the code is Python whatever the name.
    code = (
        "import evoplat.analysis as ea; "
        f"g = ea.generations_frame({json.dumps(where)}, {json.dumps(name)}); "
        f"r = ea.runs_frame({json.dumps(where)}, {json.dumps(name)}); "
        f"print(ea.grid_summary(g, r, metrics=[{json.dumps(metric)}]).to_string())"
    )
    out.print(f"  python -c {shell_quote(code)}", markup=False)


def export_folder(name: str) -> str:
    """``results/NAME``, where ``evoplat run`` suggests exporting experiment ``name``: the name
    made one safe folder name (any character but ``A-Za-z0-9._-`` becomes ``-``, leading dots
    and dashes are dropped), so that a name holding ``/`` or ``..`` never points outside
    ``results/``."""
    safe = re.sub(r"[^A-Za-z0-9._-]", "-", name).lstrip(".-")
    return f"results/{safe or 'experiment'}"


@cli_errors
def run(
    job: JobArgument,
    set_: SetOption = None,
    db: DbOption = None,
    ray_address: RayAddressOption = None,
    name: NameOption = None,
    workers: WorkersOption = None,
    inline: InlineOption = False,
    quiet: QuietOption = False,
    lease_seconds: LeaseOption = 60.0,
    max_held: HoldOption = None,
) -> None:
    """Submit a job and work on its runs until they are done.

    Running the same job again continues its unfinished runs (and does nothing if all are
    finished). Ray is started (or reached) before anything is written, so a cluster that does
    not answer leaves the database as it was.
    """
    from evoplat.driver import check_submittable, submit
    from evoplat.jobs import load_job
    from evoplat.store import resolve_url, sqlite_path

    spec = load_job(job, set_ or [])
    if name:
        spec = spec.renamed(name)
    where = _Where.of(inline, ray_address, workers)
    statuses = ("queued", "interrupted")
    executor: Executor | None = None
    path = sqlite_path(resolve_url(db))
    if path is not None and not Path(path).exists():
        executor = where.executor()  # a new database: work to do
    try:
        store = open_db(db)
    except BaseException:
        if executor is not None:
            executor.close()
        raise
    try:
        existing = check_submittable(store, spec)
        if executor is None and (existing is None or _claimable(store, existing.id, statuses) > 0):
            executor = where.executor()
        experiment, created = submit(store, spec)
        counts = store.run_counts(experiment.id)
        verb = "created" if created else "continuing"
        out.print(
            f'{verb} experiment "{experiment.name}" (id {experiment.id}): '
            f"{plural(sum(counts.values()), 'run')} in {store.url}",
            markup=False,
        )
        summary = _drive(
            store,
            executor,
            db=db,
            experiment_id=experiment.id,
            statuses=statuses,
            quiet=quiet,
            lease_seconds=lease_seconds,
            max_held=max_held,
        )
        if not created and not summary.finished and not summary.failed:
            counts = store.run_counts(experiment.id)
            out.print(
                "nothing to do: "
                + by_status(counts)
                + (" (runs held by live drivers)" if counts.get("running") else ""),
                markup=False,
            )
        _report(summary, store, db, experiment)
        if summary.failed or summary.given_up:
            raise typer.Exit(1)
    finally:
        if executor is not None:
            executor.close()
        store.close()


@cli_errors
def submit_cmd(
    job: JobArgument,
    set_: SetOption = None,
    db: DbOption = None,
    name: NameOption = None,
) -> None:
    """Queue a job's runs without working on them (see: evoplat work)."""
    from evoplat.driver import submit
    from evoplat.jobs import load_job

    spec = load_job(job, set_ or [])
    if name:
        spec = spec.renamed(name)
    store = open_db(db)
    try:
        experiment, created = submit(store, spec)
        counts = store.run_counts(experiment.id)
        if created:
            out.print(
                f'queued experiment "{experiment.name}" (id {experiment.id}): '
                f"{plural(sum(counts.values()), 'run')} in {store.url}; work on them with: "
                "evoplat work"
                f"{db_hint(store, db)}",
                markup=False,
            )
        else:
            out.print(
                f'experiment "{experiment.name}" (id {experiment.id}) was submitted before: '
                + by_status(counts),
                markup=False,
            )
    finally:
        store.close()


def _work_queue(
    db: str | None,
    experiment: str | None,
    statuses: tuple[str, ...],
    where: _Where,
    *,
    quiet: bool,
    lease_seconds: float,
    max_held: int | None,
    nothing: str | None = None,
) -> None:
    """What ``work`` and ``resume`` do: claim the runs with one of ``statuses`` (and those of
    dead drivers) and work them; ``nothing`` is said instead of the report when there was
    nothing to do."""
    store = open_db(db, initialize=False)  # a mistyped --db must not create a database
    try:
        exp = store.experiment(experiment) if experiment else None
        executor = _maybe_executor(store, exp, statuses, where)
        summary = _drive(
            store,
            executor,
            db=db,
            experiment_id=exp.id if exp else None,
            statuses=statuses,
            quiet=quiet,
            lease_seconds=lease_seconds,
            max_held=max_held,
        )
        scope = exp.id if exp else None
        if nothing is not None and not (summary.finished or summary.failed or summary.lost):
            out.print(f"{nothing}: {_standing(store, scope)}", markup=False)
            return
        _report(summary, store, db, exp)
        if "interrupted" not in statuses and not summary.stopped:
            left = store.runs(scope, ["interrupted"])
            if left:
                out.print(
                    f"{plural(len(left), 'interrupted run')} left alone: evoplat resume"
                    f"{db_hint(store, db)} continues them",
                    markup=False,
                )
        if summary.failed or summary.given_up:
            raise typer.Exit(1)
    finally:
        store.close()


def _standing(store: SqlStore, experiment_id: int | None) -> str:
    """Where the runs stand when there is nothing to do: ``12 runs, all finished``."""
    from evoplat.cli._status import effective_status

    now = store.clock()
    counts = Counter(effective_status(r, now) for r in store.runs(experiment_id))
    total = sum(counts.values())
    if total == 0:
        return "no runs"
    if len(counts) == 1:
        (status,) = counts
        return f"{plural(total, 'run')}, all {status}" if total > 1 else f"1 run, {status}"
    text = f"{plural(total, 'run')}: " + by_status(counts)
    if counts.get("running"):
        text += " (the running ones are held by live drivers)"
    if counts.get("failed"):
        text += " (evoplat requeue runs failed ones again)"
    return text


ExperimentOption = Annotated[
    str | None,
    typer.Option("--experiment", help="Only this experiment (name or id).", show_default=False),
]


@cli_errors
def work(
    db: DbOption = None,
    ray_address: RayAddressOption = None,
    experiment: ExperimentOption = None,
    workers: WorkersOption = None,
    inline: InlineOption = False,
    quiet: QuietOption = False,
    lease_seconds: LeaseOption = 60.0,
    max_held: HoldOption = None,
) -> None:
    """Claim queued runs (and runs whose driver died) and work on them until none is left.

    This is the shared queue's worker: several ``evoplat work`` on several hosts share the
    queued runs. Runs stopped on purpose (Ctrl-C, SIGTERM: ``interrupted``) are left alone;
    ``evoplat resume`` continues them.
    """
    where = _Where.of(inline, ray_address, workers)
    _work_queue(
        db,
        experiment,
        ("queued",),
        where,
        quiet=quiet,
        lease_seconds=lease_seconds,
        max_held=max_held,
    )


@cli_errors
def resume(
    db: DbOption = None,
    experiment: ExperimentOption = None,
    ray_address: RayAddressOption = None,
    workers: WorkersOption = None,
    inline: InlineOption = False,
    quiet: QuietOption = False,
    lease_seconds: LeaseOption = 60.0,
    max_held: HoldOption = None,
) -> None:
    """Continue every unfinished run: interrupted ones from their last checkpoint, and queued
    ones (submitted, or left when a command was killed before it claimed them).

    Interrupted means stopped (Ctrl-C, SIGTERM) or held by a driver that died: on this host a
    dead driver is recognised at once, elsewhere once its lease expires. Failed runs are left
    as they are (evoplat requeue runs them again).
    """
    where = _Where.of(inline, ray_address, workers)
    _work_queue(
        db,
        experiment,
        ("queued", "interrupted"),
        where,
        quiet=quiet,
        lease_seconds=lease_seconds,
        max_held=max_held,
        nothing="nothing to resume",
    )
