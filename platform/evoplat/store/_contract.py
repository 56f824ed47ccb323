"""The store contract: what the driver, the CLI and the analysis API may ask of a run database.

Guarantees every implementation gives:

* **Records, not rows.** Every method returns frozen records from :mod:`evoplat.records` or
  plain tuples; nothing returned changes when the database does.
* **One transaction per generation.** :meth:`Store.record_generation` writes a generation's new
  genomes, population, front, summary and checkpoint atomically, and only if the caller still
  holds the run's lease and the generation is the next one (never a duplicate, never a gap).
* **Leases.** A run is worked by the driver whose owner string holds its lease.
  :meth:`Store.claim_runs` hands each claimable run to exactly one caller, even when several
  drivers claim at once (Postgres: ``SELECT ... FOR UPDATE SKIP LOCKED``; SQLite: the write
  lock of ``BEGIN IMMEDIATE``).
* **Consistent reads.** :meth:`Store.snapshot` reads in one transaction, so a reader never sees
  a half-written generation, even while a run writes.
* **Thread use.** A store may be shared by threads (each call takes its own connection).
* **Managing experiments.** :meth:`Store.delete_experiment`, :meth:`Store.rename_experiment`
  and :meth:`Store.requeue_runs` are each one transaction that refuses while a live driver
  holds a run of the experiment, with the check and the change in that transaction (no claim
  can come between them).

Errors: :class:`~evoplat.errors.NotFoundError` for unknown experiments, runs or genomes;
:class:`~evoplat.errors.InputError` for a duplicate experiment name, and for managing an
experiment while a live driver holds one of its runs;
:class:`~evoplat.errors.LeaseLostError` when the caller no longer holds a run;
:class:`~evoplat.errors.DatabaseUnavailableError` when the database cannot be reached.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator, Mapping, Sequence
from contextlib import AbstractContextManager
from typing import Literal, NamedTuple, cast

from evoplat.records import (
    Checkpoint,
    ExperimentRecord,
    FailureRecord,
    GenerationRecord,
    GenomeRecord,
    NewExperiment,
    RunRecord,
)

TableName = Literal[
    "runs", "generations", "genomes", "population", "fronts", "failures", "lineages"
]
"""The tables a reader can stream (the export's file names)."""


class GenerationRow(NamedTuple):
    """A row of the ``generations`` table as :meth:`StoreReader.rows` gives it."""

    run_id: int
    generation: int
    population_size: int
    front_size: int
    children: int
    best_genome_id: int
    summary: str


class PopulationRow(NamedTuple):
    """A member of a generation's population (the ``population`` view)."""

    run_id: int
    generation: int
    position: int
    genome_id: int
    in_front: bool


class FrontRow(NamedTuple):
    """A member of a generation's Pareto front (the ``fronts`` view)."""

    run_id: int
    generation: int
    position: int
    population_position: int | None
    genome_id: int


class StatusTotals(NamedTuple):
    """An experiment's runs of one status, totalled by the database (see
    :meth:`StoreReader.run_totals`)."""

    status: str
    runs: int
    generations_recorded: int
    """Generations these runs have recorded (a run at generation g has recorded g + 1)."""
    generations_total: int
    """Generations these runs are to record (``generations`` + 1 each, generation 0 too)."""
    fingerprint: int
    """The sum over these runs of (id mod 10007 + 1) x (last generation + 2), the last
    generation -1 before generation 0: it changes when one of them records a generation."""


class DeletedRows(NamedTuple):
    """What :meth:`Store.delete_experiment` deleted: the experiment, and its rows per table
    (a generation's row holds its population and its Pareto front)."""

    experiment_id: int
    name: str
    runs: int
    generations: int
    genomes: int
    checkpoints: int
    lineages: int
    failures: int


TABLE_COLUMNS: dict[str, tuple[str, ...]] = {
    "generations": GenerationRow._fields,
    "genomes": (
        "run_id",
        "genome_id",
        "local_id",
        "parent_id",
        "lineage_id",
        "birth_generation",
        "operator",
        "data",
        "metrics",
    ),
    "population": PopulationRow._fields,
    "fronts": FrontRow._fields,
    "failures": ("run_id", "generation", "genome_id", "attempt", "worker", "error", "created_at"),
    "lineages": (
        "run_id",
        "lineage_id",
        "born_generation",
        "ended_generation",
        "parent_lineage_id",
        "origin",
        "data",
    ),
}
"""Columns of :meth:`StoreReader.rows` per table; ``summary``, ``metrics`` and ``data`` are
JSON text."""


class StoreReader(ABC):
    """Read access; on a snapshot every call sees the same committed state."""

    @abstractmethod
    def experiment(self, ref: str | int) -> ExperimentRecord:
        """The experiment with this id (an int or a string of digits) or name."""

    @abstractmethod
    def experiments(self) -> list[ExperimentRecord]:
        """Every experiment, oldest first, with run counts per status."""

    @abstractmethod
    def runs(
        self, experiment_id: int | None = None, statuses: Sequence[str] | None = None
    ) -> list[RunRecord]:
        """Runs (of one experiment, with some statuses), by id, each with its last summary."""

    @abstractmethod
    def run(self, run_id: int) -> RunRecord:
        """One run."""

    @abstractmethod
    def rows(self, table: TableName, run_ids: Sequence[int]) -> Iterator[tuple[object, ...]]:
        """Stream a table's rows for some runs (columns: :data:`TABLE_COLUMNS`), ordered by run
        and then by the table's key."""

    def generation_rows(self, run_ids: Sequence[int]) -> Iterator[GenerationRow]:
        """:meth:`rows` of ``generations``, typed."""
        for row in self.rows("generations", run_ids):
            yield cast(GenerationRow, row)

    @abstractmethod
    def sampled_generation_rows(
        self, run_ids: Sequence[int], every: int
    ) -> Iterator[GenerationRow]:
        """:meth:`generation_rows` of every ``every``-th generation (0, every, 2 every, ...)
        and of each run's last recorded one, chosen by the database (reports of big sweeps
        read a few hundred generations per run, not all of them)."""

    @abstractmethod
    def members(self, run_id: int, generation: int) -> tuple[list[int], list[int], int]:
        """One generation's population and Pareto front (genome ids, in their orders) and
        its best genome's id; raises NotFoundError if the run has not recorded it."""

    @abstractmethod
    def genome_count(self, run_ids: Sequence[int]) -> int:
        """How many genomes these runs have recorded (counted by the database)."""

    @abstractmethod
    def row_count(self, table: TableName, run_ids: Sequence[int]) -> int:
        """How many rows :meth:`rows` gives of ``table`` for these runs, counted by the
        database without reading them (``population`` and ``fronts`` from each generation's
        sizes)."""

    @abstractmethod
    def last_fronts(self, run_ids: Sequence[int]) -> dict[int, tuple[int, list[int]]]:
        """Each run's last recorded generation and its Pareto front (genome ids), by run id;
        runs with no generation yet are left out."""

    def population_rows(self, run_ids: Sequence[int]) -> Iterator[PopulationRow]:
        """:meth:`rows` of ``population``, typed."""
        for row in self.rows("population", run_ids):
            yield cast(PopulationRow, row)

    def front_rows(self, run_ids: Sequence[int]) -> Iterator[FrontRow]:
        """:meth:`rows` of ``fronts``, typed."""
        for row in self.rows("fronts", run_ids):
            yield cast(FrontRow, row)

    @abstractmethod
    def genomes(self, run_id: int, genome_ids: Sequence[int]) -> list[GenomeRecord]:
        """Some genomes of a run, in the order asked; raises NotFoundError for a missing one."""

    @abstractmethod
    def ancestry(self, run_id: int, genome_id: int) -> list[GenomeRecord]:
        """The genome and its ancestors, child first (one recursive query)."""

    @abstractmethod
    def checkpoint(self, run_id: int) -> Checkpoint | None:
        """The run's latest checkpoint (without members), or ``None`` before generation 0."""

    def run_totals(self, experiment_id: int) -> list[StatusTotals]:
        """The experiment's runs totalled per status, in status order: a few numbers whatever
        the number of runs (what the dashboard polls), so that a run changing status or
        recording a generation changes them. A SQL store totals in the database."""
        totals: dict[str, StatusTotals] = {}
        for r in self.runs(experiment_id):
            last = -1 if r.generation is None else r.generation
            t = totals.get(r.status, StatusTotals(r.status, 0, 0, 0, 0))
            totals[r.status] = StatusTotals(
                r.status,
                t.runs + 1,
                t.generations_recorded + last + 1,
                t.generations_total + r.generations + 1,
                t.fingerprint + (r.id % 10007 + 1) * (last + 2),
            )
        return [totals[s] for s in sorted(totals)]

    def runs_by_ids(self, ids: Sequence[int]) -> list[RunRecord]:
        """The runs with these ids (those that exist), by id. A SQL store reads only those."""
        wanted = set(ids)
        return [r for r in self.runs() if r.id in wanted]

    def run_page(self, experiment_id: int, offset: int, limit: int) -> list[RunRecord]:
        """The experiment's runs in id order from the ``offset``-th (0: the first), at most
        ``limit`` of them. A SQL store reads only those."""
        return self.runs(experiment_id)[max(0, offset) : max(0, offset) + max(0, limit)]


class Store(StoreReader):
    """A run database. Implementations: :class:`evoplat.store.SqlStore` (SQLite, Postgres)."""

    url: str
    """The database URL with any password masked (safe to print)."""

    @abstractmethod
    def snapshot(self) -> AbstractContextManager[StoreReader]:
        """A reader whose calls all see one consistent state."""

    @abstractmethod
    def create_experiment(self, experiment: NewExperiment) -> ExperimentRecord:
        """Create an experiment and all its runs (``queued``) in one transaction."""

    @abstractmethod
    def claim_runs(
        self,
        owner: str,
        *,
        limit: int,
        lease_seconds: float,
        statuses: Sequence[str] = ("queued",),
        experiment_id: int | None = None,
        expired: bool = False,
        takeover: Sequence[str] = (),
    ) -> list[RunRecord]:
        """Claim up to ``limit`` runs for ``owner`` and set them ``running`` under a lease.

        Claimable: runs with one of ``statuses``; with ``expired``, ``running`` runs whose lease
        has expired; and ``running`` runs held by an owner in ``takeover`` (holders known to
        be dead). Each run goes to exactly one claimer.
        """

    @abstractmethod
    def renew_leases(self, owner: str, run_ids: Sequence[int], lease_seconds: float) -> set[int]:
        """Extend the leases ``owner`` holds; returns the ids it still holds."""

    @abstractmethod
    def record_generation(self, owner: str, record: GenerationRecord, lease_seconds: float) -> None:
        """Write one generation atomically (and extend the lease).

        Raises:
            LeaseLostError: ``owner`` does not hold the run, or the generation is not the
                run's next one; nothing is written.
        """

    @abstractmethod
    def finish_run(self, owner: str, run_id: int) -> None:
        """Mark a held run ``finished`` and release it."""

    @abstractmethod
    def fail_run(self, owner: str, run_id: int, error: str) -> None:
        """Mark a held run ``failed`` with an error message and release it."""

    @abstractmethod
    def release_runs(self, owner: str, run_ids: Sequence[int], status: str) -> None:
        """Release held runs with a new status (``interrupted`` or ``queued``)."""

    @abstractmethod
    def undo_claim(self, owner: str, run: RunRecord) -> None:
        """Give back a run that ``owner`` claimed (``run`` as :meth:`claim_runs` returned it)
        and has not worked: its status, lease, heartbeat, start time and error become what
        they were before the claim, so that the database is as if it had not been claimed."""

    @abstractmethod
    def record_failures(self, failures: Sequence[FailureRecord]) -> None:
        """Record failed evaluation attempts."""

    @abstractmethod
    def check_not_held(self, experiment_id: int, *, dead_holders: Sequence[str] = ()) -> None:
        """Raise the error that :meth:`delete_experiment` would raise now if a live driver
        holds a run of the experiment (a read: to refuse before asking a person to confirm).

        Live: ``running`` with a lease that has not expired, by a holder not in
        ``dead_holders`` (holders known to be dead, as for :meth:`claim_runs`' ``takeover``).

        Raises:
            NotFoundError: no such experiment.
            InputError: a live driver holds one of its runs (the message names them).
        """

    @abstractmethod
    def delete_experiment(
        self, experiment_id: int, *, dead_holders: Sequence[str] = ()
    ) -> DeletedRows:
        """Delete an experiment with its runs and everything recorded of them (genomes,
        generations with their populations and fronts, checkpoints, lineages, evaluation
        failures), in one transaction.

        Raises:
            NotFoundError: no such experiment.
            InputError: a live driver holds one of its runs (see :meth:`check_not_held`);
                nothing is deleted.
        """

    @abstractmethod
    def rename_experiment(
        self, experiment_id: int, name: str, *, dead_holders: Sequence[str] = ()
    ) -> ExperimentRecord:
        """Rename an experiment, in one transaction: its stored job and its runs' parameters
        then say the new name, as if the job had been submitted under it. Renaming to its
        own name changes nothing.

        Raises:
            NotFoundError: no such experiment.
            ExperimentExistsError: another experiment has that name.
            InputError: the name is not one a job could give (empty, too long, control
                characters, all digits), or a live driver holds one of its runs.
        """

    @abstractmethod
    def requeue_runs(
        self,
        experiment_id: int,
        statuses: Sequence[str] = ("failed",),
        *,
        dead_holders: Sequence[str] = (),
    ) -> list[RunRecord]:
        """Put the experiment's runs with one of ``statuses`` (``failed``, ``interrupted``)
        back in the queue, in one transaction; returns them, now ``queued``.

        Their error, end time and lease are cleared. A driver that claims such a run
        continues it from its last checkpoint (or starts it again if it has none), so that its
        results are those of a run that never stopped. With ``interrupted``, ``running`` runs
        whose driver is gone (lease expired, or holder in ``dead_holders``) count as
        interrupted.

        Raises:
            NotFoundError: no such experiment.
            InputError: a live driver holds one of its runs; nothing is changed.
        """

    @abstractmethod
    def close(self) -> None:
        """Release connections."""

    def run_counts(self, experiment_id: int) -> Mapping[str, int]:
        """Runs of an experiment per status."""
        counts: dict[str, int] = {}
        for run in self.runs(experiment_id):
            counts[run.status] = counts.get(run.status, 0) + 1
        return counts
